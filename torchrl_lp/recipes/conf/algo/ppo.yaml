# Clipped PPO (PPO-LP with loop_penalty: true, Eq. 11: advantage x phi after normalisation): lr 1e-4, clip 0.1,
# entropy 2e-4. The fields: torchrl_lp.training.configs.PPOConfig.
defaults:
  - _self_
  # The env's settings for this family, where it has some (env.algo_settings: ??? in its env file): after this file.
  - optional /env_algo: ${env}_ppo
name: ${algo_name:${.family},${.loop_penalty}}  # ppo, or ppo_lp with LP: the run directory's and results' algo
family: ppo
loop_penalty: false  # true: the LP variant; algo=ppo_lp is this file with loop_penalty: true
lr: 1.0e-4
clip_epsilon: 0.1
entropy_coeff: 2.0e-4
gae_lambda: 0.95
mask_value_target: false
normalize_advantage: true
epochs: 4
minibatch_size: 256
# Baselines (torchrl_lp/training/variants.py); these defaults leave the algorithm as it is.
time_aware: false          # the remaining steps as one more network input (an image channel or a feature)
living_penalty: 0.0        # a cost per step
revisit_penalty: 0.0       # a cost per transition into a state already visited in the episode (env.metric)
