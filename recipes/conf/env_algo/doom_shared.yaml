# @package _global_
# Run-level settings shared by every algorithm on env=doom (each doom_<algo>.yaml includes this file), sized so that
# one run fits in 60 minutes on this 2-core CPU machine. Measured (README, "Training on ViZDoom"): a training
# iteration (262 collected steps + the update) takes 0.9 s on a quiet machine and 2.7 s under the other agents' load;
# greedy evaluation runs 150-390 steps/s.
train:
  episodes: 400       # 18 min of training under load (400 x 2.7 s); raise it on a quiet machine (0.9 s per episode)
  num_envs: 1         # one in-process GymEnv: a 2-worker ParallelEnv collected 0.75-1.21x the steps/s of one env (4
                      # measurements), too little for 2 more processes on shared cores and half the updates per episode
eval:
  every: 25           # 10 greedy episodes every 25 training episodes: the paper's every-episode test would cost more
                      # than the training itself (an untrained greedy policy often times out: 262 steps per episode)
  episodes: 10        # the paper tests ten episodes
  num_envs: 1         # episodes one after the other in-process: a batched eval env would start one engine per sub-env
  final_episodes: 1000  # the issue's final evaluation: 3-29 min under load (mean length 24-262 steps at 150 steps/s)
  final_num_envs: 1   # the generic default (100) would start 100 engine processes
checkpoint:
  every: 25           # a checkpoint every ~1-2 minutes of training
