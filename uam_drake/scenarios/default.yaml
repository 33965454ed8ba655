# The default scenario: the full UAM mission. The vehicle starts landed 1.6 m
# in front of the ArUco target rig, takes off to 1 m, flies to a waypoint
# from which the on-arm camera sees the rig, servos the camera to the
# desired pose 0.6 m from the rig by uncalibrated IBVS on rendered pixels
# (ArUco detector, UPnP with refinement and focal filter, a 20 % focal
# initialization error) through the task-priority controller (safety, servo,
# arm CoG alignment, joint limits), and lands. Every key is documented in
# uam_drake/scenario.py and uam_drake/control/controller_config.py.
seed: 0
target:
  kind: rig
vision:
  feature_source: rendered
  corner_refinement: edges
servo:
  method: uibvs
  gain: 0.3
  assumed_focal_length: 960.0  # a 20 % initialization error
  # The camera pose reached from a level hover with the arm at mid-range,
  # 0.6 m from the rig centre along the optical axis.
  desired_camera_pose: {translation: [0.376, 0.0, 0.618], rpy_deg: [-153.84, 29.76, 44.69]}
  max_linear_speed: 0.3
  max_angular_speed: 0.5
station:
  start: landed
  target_pose: {translation: [1.6, 0.0, 0.0], rpy_deg: [0.0, 0.0, 180.0]}
  camera_rate: 20.0            # the one rate of the controller half
mission:
  takeoff_altitude: 1.0
  # The rig in view from 1.0 m along the optical axis.
  waypoints: [[0.91, -0.051, 1.081]]
  waypoint_yaw_deg: [30.99]
controller:
  tasks: [I, S, G, L]
  law: hierarchical
