# Classical IBVS baseline in the free-camera setting: a fixed focal length
# 20 % off, s* built from the assumed camera (the paper's Fig. 2d case).
seed: 1
noise:
  pixel_std: 1.0
servo:
  method: classical
  assumed_focal_length: 960.0
  classical_depth: pnp
