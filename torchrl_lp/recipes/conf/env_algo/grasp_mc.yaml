# @package _global_
# MC on the paper's MC network (Fig. 7 right) from 64x64 pixels: the neural-network counterparts of Table 2's tabular
# settings (the paper trains PPO on this task; MC runs because the losses are generic).
defaults:
  - grasp_shared
  - _self_
env:
  algo_settings: grasp_mc  # this file, for the check that env=grasp has settings for algo family mc
train:
  episodes: 8000
checkpoint:
  every: 500
algo:
  lr: 1.0e-4          # Adam; Table 2's 0.01 is a Q-table's SGD step
  update: minibatch   # random minibatches over the episode's transitions instead of one whole-episode step
  minibatch_size: 32  # an episode of 5-30 transitions gives 1 Adam step (the episode itself)
  epochs: 1           # each episode is learnt from once, as in Monte-Carlo control
