"""The feedback loop (section 3): the model fitted to the tracked points, the checks, the zoomed
re-segmentation, occlusion, and the streaming loop."""
