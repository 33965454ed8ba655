"""The SITL vehicle: the simulated station behind a PX4-like MAVLink
endpoint, an emulated Dynamixel bus on a pseudo-terminal and an MJPEG camera
stream, so ``uam-drake deploy`` runs against it unchanged.

- :mod:`uam_drake.sitl.vehicle` — ``SitlVehicle`` (station + simulator in
  real time) and ``MavlinkVehicle`` (the MAVLink 2 endpoint);
- :mod:`uam_drake.sitl.px4` — ``Px4Commander``, the PX4 personality (its
  rules from PX4's source: docs/sitl_px4.md);
- :mod:`uam_drake.sitl.dynamixel_server` — ``DynamixelBusServer``;
- :mod:`uam_drake.sitl.camera_stream` — ``MjpegServer``;
- :mod:`uam_drake.sitl.cli` — ``uam-drake sitl``.
"""
