"""Pictures: overlays of the tracking on footage, stage contact sheets, the rig's preview renderer."""
