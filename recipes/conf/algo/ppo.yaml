# Clipped PPO: lr 1e-4, clip 0.1, entropy 2e-4.
name: ppo
family: ppo
loop_penalty: false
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
