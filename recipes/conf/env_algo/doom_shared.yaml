# @package _global_
# Run-level settings shared by every algorithm on env=doom (each doom_<algo>.yaml includes this file), sized so that
# one run fits in 60 minutes on a 2-core CPU machine: see docs/sections/doom_training.md for the measured figures.
train:
  episodes: 300       # ~29 min of collection at the measured ~90 agent steps/s (300 x 262 steps, every step a conv forward)
  num_envs: 1         # one in-process GymEnv: a 2-worker ParallelEnv was no faster on 2 shared cores (measured)
eval:
  every: 25           # 10 greedy episodes every 25 training episodes (the paper's every-episode test would double the run)
  episodes: 10        # the paper tests ten episodes
  num_envs: 1         # episodes run one after the other in-process (an eval ParallelEnv would spawn one engine per env)
  final_episodes: 1000  # the issue's final evaluation
  final_num_envs: 1   # the default 100 would start 100 engine processes
checkpoint:
  every: 25           # a checkpoint every ~2.5 min of training
