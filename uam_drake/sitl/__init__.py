"""The SITL vehicle: the simulated station behind a PX4-like MAVLink
endpoint, an emulated Dynamixel bus on a pseudo-terminal and an MJPEG camera
stream, so ``uam-drake deploy`` runs against it unchanged."""
