# The free-camera uncalibrated servo on rendered pixels: a free-flying VTK
# camera looks at the ArUco target rig, the marker detector feeds UIBVS
# (refined + filtered), with a 20 % focal initialization error.
seed: 0
target:
  kind: rig
vision:
  feature_source: rendered
  corner_refinement: edges
servo:
  method: uibvs
  assumed_focal_length: 960.0
  desired_camera_pose: {translation: [0.55, 0.0, 0.60], rpy_deg: [-129.29, 0.0, 90.0]}
free_camera:
  initial_pose: {translation: [0.85, 0.3, 0.85], rpy_deg: [-128.8, 11.8, 100.11]}
  duration: 50.0
