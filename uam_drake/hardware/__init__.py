"""The hardware station: a MAVLink autopilot link (pymavlink), the arm's
Dynamixel bus and a cv2.VideoCapture camera behind the station port
contract. ``frames`` holds the one NED/FRD ↔ project-frame conversion."""
