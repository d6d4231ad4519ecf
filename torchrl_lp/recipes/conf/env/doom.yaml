# The ViZDoom two-route navigation (the paper's Fig. 5b): pixels in, success = reaching the goal room.
name: doom
# Per-algorithm settings: env_algo/doom_<family>.yaml fills this in (an algo family without one is refused).
algo_settings: ???
kwargs:
  # 262 actions = 1048 tics = 30 s of game time: 3.6x the scripted detour's 72 steps, and a uniformly random policy
  # still succeeds 3.5 % of the time (docs/envs/doom.md). An episode that times out costs max_steps agent steps (the
  # collector steps an env only while its episode runs), so this limit bounds a run's wall time.
  max_steps: 262
  observation_key: pixels  # the policy reads only the RGB frame; position feeds the loop mask alone
  env_kwargs:
    frame_size: [64, 64]   # the paper's MC network input (Fig. 7 right), RGB
    grayscale: false
metric:               # the loop mask's "same state": the same 32 x 32 map-unit cell of the privileged (x, y)
  _target_: torchrl_lp.transforms.GridCell
  key: position
  # 32 units = one walking action (~32 units), so walking on never stays three steps in one cell; corridors are 3
  # cells wide. Measured masked fraction (6 episodes each): scripted detour 22 % (18 % at 16 units: its turns in
  # place, masked by any position metric; 35 % at 64, 53 % at 96), scripted short route 8-10 %, random policy 16-60 %.
  cell_size: 32.0
