# @package _global_
# Run-level settings shared by every algorithm on env=doom (each doom_<family>.yaml includes this file), sized so that
# one run fits in about an hour on CPUs (docs/recipes.md, "Run budgets").
train:
  episodes: 400
  num_envs: 1         # one episode per update, the setting every doom figure so far was measured with. N > 1 runs N
                      # engines in one BatchedDoomEnv (this process, no workers) but makes N times fewer updates
eval:
  every: 25           # 10 greedy episodes every 25 training episodes: the paper's every-episode test would cost more
                      # than the training itself (an untrained greedy policy often times out: 262 steps per episode)
  episodes: 10        # the paper tests ten episodes
  num_envs: 10        # one BatchedDoomEnv of 10 engines (~18 MB and ~0.2 s to start each): the 10 episodes side by side
  final_episodes: 1000  # the issue's final evaluation: 100 episodes per engine, each engine stopping at its last one
  final_num_envs: 10  # 10 engines in one process, stepped in threads, one policy call per step for all 10
checkpoint:
  every: 25
