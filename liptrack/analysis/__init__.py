"""The paper's section 2: one frame's image analysis, no 3-D (LUX hue, k-means, the lip box and its
M filter, corners, snakes, Lucas-Kanade, face framing) and the Tracker that chains it."""
