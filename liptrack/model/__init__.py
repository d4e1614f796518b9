"""The face model: the rig, FAPs and their units, calibration and head pose, dynamics, mapping
tables (retargeting), the camera and the rig's lip curves."""
