# The simulated UAM station hovering 1 m up with the on-arm camera rendering
# at 20 Hz and one obstacle 1 m to its left (a smoke scenario for the plant
# half; the full mission scenario comes with the mission).
seed: 0
station:
  start: hovering
  initial_base_position: [0.0, 0.0, 1.0]
  render_camera: true
  obstacles:
    - {shape: cylinder, size: [0.05, 2.0], pose: {translation: [0.0, 1.0, 1.0]}}
