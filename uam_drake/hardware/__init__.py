"""The hardware station: a MAVLink autopilot link (pymavlink), the arm's
Dynamixel bus and a cv2.VideoCapture camera behind the station port
contract, and ``uam-drake deploy``.

- ``frames``: the one NED/FRD ↔ project-frame conversion;
- ``mavlink_transport``, ``mavlink_link``: the autopilot link;
- ``dynamixel_table``, ``arm_bus``: the arm's servo bus;
- ``camera_capture``: the frame grabber;
- ``obstacles``: obstacle vectors from the configured static obstacles;
- ``station``: ``HardwareStation`` (``MakeUamStation(scenario,
  hardware=True)``);
- ``deploy``: ``RunDeploy``, the real-time loop.
"""
