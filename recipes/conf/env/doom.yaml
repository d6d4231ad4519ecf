# The ViZDoom two-route navigation (the paper's Fig. 5b): pixels in, success = reaching the goal room.
name: doom
kwargs:
  max_steps: 525      # 2100 tics / frame skip 4 = 60 s of game time (the env's default)
  observation_key: pixels  # the policy reads only the 3x64x64 RGB frame; position is for the loop mask alone
  env_kwargs:
    frame_size: [64, 64]   # the paper's MC network input (Fig. 7 right)
    grayscale: false
metric:               # the loop mask's "same state": the same 64 x 64 map-unit cell of the privileged (x, y)
  _target_: torchrl_lp.transforms.GridCell
  key: position
  cell_size: 64.0
