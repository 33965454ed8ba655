# The default mission (default.yaml) with the adaptive servo gain
# λ(‖e‖∞) in the manner of ViSP's vpAdaptiveGain instead of the constant
# gain: λ0 = 2.0 /s at the goal, λ∞ = 0.5 /s far from it, slope λ'0 =
# 0.05 /(s·px) (uam_drake/control/config.py, AdaptiveGainConfig). Everything
# else is the default mission; docs/precision_hold.md has the measurements.
seed: 0
target:
  kind: rig
vision:
  feature_source: rendered
  corner_refinement: edges
servo:
  method: uibvs
  gain: 0.3                    # unused: the adaptive gain below replaces it
  assumed_focal_length: 960.0  # a 20 % initialization error
  # The camera pose reached from a level hover with the arm at mid-range,
  # 0.6 m from the rig centre along the optical axis.
  desired_camera_pose: {translation: [0.376, 0.0, 0.618], rpy_deg: [-153.84, 29.76, 44.69]}
  max_linear_speed: 0.3
  max_angular_speed: 0.5
  adaptive_gain: {enabled: true, gain_at_zero: 2.0, gain_at_infinity: 0.5,
                  slope_at_zero: 0.05}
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
