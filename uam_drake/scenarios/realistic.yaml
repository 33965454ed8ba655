# The realistic scenario: the default mission (default.yaml, repeated
# here) in realistic flight conditions (docs/design.md §9): a 3.5 m/s mean
# wind with Dryden turbulence of moderate intensity (W20 = the mean wind:
# σ_u = σ_v ≈ 0.69 m/s, σ_w = 0.35 m/s), RotorS' motor lag, rotor drag
# and ground effect, body and arm drag, noisy and biased attitude and
# gyro, a motion-capture odometry (100 Hz, 5 ms, 0.5 mm) and a 30 ms
# camera latency, which the estimator compensates. Tuned for the wind: a
# stiffer velocity loop (the default's lets gusts push the camera 10+ cm
# off during the precision hold) and the adaptive servo gain of
# adaptive_gain.yaml. `uam-drake sweep` draws the wind's direction per
# seed (--wind-speed also its speed).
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
  latency_compensation: true
  adaptive_gain: {enabled: true, gain_at_zero: 2.0, gain_at_infinity: 0.5,
                  slope_at_zero: 0.05}
station:
  camera_latency: 0.03         # exposure to delivery [s]
  rotors:
    dynamics: true             # RotorS motor lag (12.5 ms up, 25 ms down)
    rotor_drag_coefficient: 8.06428e-5
    ground_effect: true
  drag:
    base_drag_area: [0.02, 0.02, 0.04]   # C_d A along x_B, y_B, z_B [m²]
    arm_link_drag_area: 0.001            # each arm link and the camera [m²]
  wind:
    mean_velocity: [-3.0, 1.8, 0.0]      # 3.5 m/s, the air moving this way
    turbulence: dryden
  sensors:
    enabled: true              # the defaults of StationSensorConfig, but:
    # 0.5 mm position noise (a Vicon-class system): at the default 1 mm
    # the supervisor's touchdown test (z still to 1.5 mm between 50 ms
    # samples for 1 s) almost never passes on a landing above the start
    # height, and the mission would run to its duration.
    odometry_noise_std: 0.0005
  attitude_loop:               # stiffer velocity loop against the gusts
    velocity_kp: [5.0, 5.0, 5.0]
    velocity_ki: [5.0, 5.0, 3.0]
  start: landed
  target_pose: {translation: [1.6, 0.0, 0.0], rpy_deg: [0.0, 0.0, 180.0]}
  camera_rate: 20.0            # the one rate of the controller half
mission:
  # In the gusts the estimated error seldom stays under the default 10 %
  # of the thresholds: the precision hold starts at 30 % (1.5 cm, 7.8 mrad).
  hold_settle_fraction: 0.3
  takeoff_altitude: 1.0
  # The rig in view from 1.0 m along the optical axis.
  waypoints: [[0.91, -0.051, 1.081]]
  waypoint_yaw_deg: [30.99]
controller:
  tasks: [I, S, G, L]
  law: hierarchical
