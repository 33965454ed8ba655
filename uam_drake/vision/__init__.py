"""Perception: uncalibrated PnP and the focal-length filter, the
calibration-free image Jacobian, the ArUco target rig and its detector, and
the paper's planar-marker features. Nothing here knows about the plant,
the controller or the hardware."""
