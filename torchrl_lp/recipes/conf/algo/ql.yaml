# Q-learning (QL-LP with loop_penalty: true, Eq. 10; Algorithm 1's update rule is `update: sequential`): lr and
# epsilon from the paper's Tables 2-3. The fields: torchrl_lp.training.configs.QLConfig.
defaults:
  - _self_
  # The env's settings for this family, where it has some (env.algo_settings: ??? in its env file): after this file.
  - optional /env_algo: ${env}_ql
name: ${algo_name:${.family},${.loop_penalty}}  # ql, or ql_lp with LP: the run directory's and results' algo
family: ql
loop_penalty: false  # true: the LP variant; algo=ql_lp is this file with loop_penalty: true
lr: 0.1
epsilon_low: 0.3
epsilon_high: 0.3
epochs: 1
minibatch_size: 0
update: episode_mean  # one SGD step per episode, each (state, action) by its mean error; Algorithm 1 literally: sequential
target_update_interval: 0
# Baselines and LP variants (torchrl_lp/training/variants.py); these defaults leave the algorithm as it is.
time_aware: false          # the remaining steps in the input (a table axis; one more network input)
living_penalty: 0.0        # a cost per step
revisit_penalty: 0.0       # a cost per transition into a state already visited in the episode (env.metric)
loop_mask_actions: all     # greedy: LP masks only loops made entirely of greedy actions
epsilon_decay_episodes: 0  # > 0: epsilon falls linearly to 0 over this many training episodes
