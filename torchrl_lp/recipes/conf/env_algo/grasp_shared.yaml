# @package _global_
# Run-level settings shared by every algorithm on env=grasp (each grasp_<family>.yaml includes this file and sizes its
# own budget, so that one run fits in about an hour on CPUs: docs/recipes.md, "Run budgets"). An episode
# costs at most max_steps = 30 agent steps (the collector stops an env at its episode's end).
train:
  num_envs: 1         # one episode per update (PPO sets 4); N > 1 runs N PyBullet clients in one BatchedGraspEnv
eval:
  every: 40           # 10 greedy episodes every 40 updates: every 40 training episodes at num_envs 1
  episodes: 10        # the paper tests ten episodes
  num_envs: 5         # one BatchedGraspEnv of 5 PyBullet clients, 2 episodes each (a client: ~70 MB, ~1-2 s to build)
  final_episodes: 1000  # the issue's final evaluation: 125 episodes per client, each client stopping at its last one
  final_num_envs: 8   # 8 clients in one process, one policy call per step for all 8 (the default 100: ~7 GB)
