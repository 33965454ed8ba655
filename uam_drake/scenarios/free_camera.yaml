# The free-camera uncalibrated visual servo of the
# paper's Sec. V-A, with this project's
# refinement and focal-length filter switched on. Every key is documented in
# uam_drake/scenario.py; keys left out keep the defaults written there.
seed: 0
camera:
  width: 640
  height: 480
  focal_length: 800.0          # true α [px]: a 10 mm lens on 12.5 µm pixels
  principal_point: [319.5, 239.5]
target:
  kind: random
  num_points: 20
  half_extent: [0.1, 0.1, 0.1]
noise:
  pixel_std: 0.5
servo:
  method: uibvs
  gain: 0.125
  assumed_focal_length: 960.0  # a 20 % initialization error
  desired_camera_pose: {translation: [0.0, 0.0, 0.5], rpy_deg: [180.0, 0.0, 0.0]}
  desired_features: reproject
  refine: true
  focal_filter: true
success:
  position_tolerance: 0.05
  orientation_tolerance: 0.026
free_camera:
  initial_pose: {translation: [0.15, -0.1, 0.85], rpy_deg: [-170.0, 8.0, 35.0]}
  duration: 50.0
  camera_rate: 10.0            # the servo period 0.1 s of the paper
