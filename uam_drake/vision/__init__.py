"""Vision: uncalibrated PnP, the calibration-free image Jacobian, feature sources."""
