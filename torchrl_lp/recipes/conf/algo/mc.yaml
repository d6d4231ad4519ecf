# Monte-Carlo control (MC-LP with loop_penalty: true, Eq. 9): lr 0.01, epsilon drawn from [0, 0.5] per episode.
# The fields: torchrl_lp.training.configs.MCConfig.
defaults:
  - _self_
  # The env's settings for this family, where it has some (env.algo_settings: ??? in its env file): after this file.
  - optional /env_algo: ${env}_mc
name: ${algo_name:${.family},${.loop_penalty}}  # mc, or mc_lp with LP: the run directory's and results' algo
family: mc
loop_penalty: false  # true: the LP variant; algo=mc_lp is this file with loop_penalty: true
lr: 0.01
epsilon_low: 0.0
epsilon_high: 0.5
epochs: 1
minibatch_size: 0
update: episode_mean  # one SGD step per episode, each (state, action) by its mean error; Algorithm 1 literally: sequential
# Baselines and LP variants (torchrl_lp/training/variants.py); these defaults leave the algorithm as it is.
time_aware: false          # the remaining steps in the input (a table axis; one more network input)
living_penalty: 0.0        # a cost per step
revisit_penalty: 0.0       # a cost per transition into a state already visited in the episode (env.metric)
loop_mask_actions: all     # greedy: LP masks only loops made entirely of greedy actions
epsilon_decay_episodes: 0  # > 0: epsilon falls linearly to 0 over this many training episodes
