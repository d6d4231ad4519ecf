# The PyBullet Kinova Jaco2 grasp past a wall with a noisy gap (the paper's Fig. 5c): pixels in, success = the cube lifted.
name: grasp
# Per-algorithm settings: env_algo/grasp_<family>.yaml fills this in (an algo family without one is refused).
algo_settings: ???
kwargs:
  # 30 actions: 2.7x the safe route's 11 steps (the risky one takes 5); a truncated episode is a failure. Every training
  # episode costs at most max_steps agent steps (the collector steps an env only while its episode runs).
  max_steps: 30
  observation_key: pixels  # the policy reads only the 64x64 RGB camera frame (Fig. 7 left); ee_pose feeds the loop mask alone
  env_kwargs:
    # The fast mode, ~4x fewer seconds per PPO episode (measured): env.kwargs.env_kwargs.obs_mode=state
    # env.kwargs.observation_key=observation (a 7-vector of hand and cube positions and the grasp flag, not the paper's).
    obs_mode: pixels
    width: 64
    height: 64
    # A uniformly random policy succeeds 4.4 % from random starts against 0.1 % from the fixed start
    # (docs/envs/grasp.md), so PPO finds the sparse reward at all.
    start: random
  eval_env_kwargs:     # evaluation (every check and the final 1000 episodes) starts where the task starts
    start: fixed
metric:               # the loop mask's "same state": the same 10 cm lattice cell of the privileged end-effector position
  _target_: torchrl_lp.transforms.GridCell
  key: ee_pose
  # One action moves the hand's target by one 10 cm lattice step, so cells of one step with the lattice points
  # (start (0.45, -0.20, 0.23) + k * 0.1) at their centres: the IK's few-mm tracking error never flips a cell, and two
  # steps share a cell exactly when the hand came back to the same lattice point.
  cell_size: 0.1
  origin: [0.40, -0.25, 0.18]
