# @package _global_
# Run-level settings shared by every algorithm on env=grasp (each grasp_<algo>.yaml includes this file and sizes its
# own budget), so that one run fits in 60 minutes on the 2-core CPU machine: the README ("Training on the grasp env") has the
# measured figures. An episode costs max_steps = 30 agent steps (the collector runs every env 30 steps per iteration).
train:
  num_envs: 1         # one in-process GymEnv: ParallelEnv workers collect no faster on 2 shared cores (measured)
eval:
  every: 40           # 10 greedy episodes every 40 updates: every 40 training episodes at num_envs 1 (~1.3 s each)
  episodes: 10        # the paper tests ten episodes
  num_envs: 1         # episodes one after the other in-process (the config default 10 would start 10 worker processes)
  final_episodes: 1000  # the issue's final evaluation: ~2-3 min at ~4.4 ms per greedy step
  final_num_envs: 1   # the default 100 would start 100 PyBullet worker processes
