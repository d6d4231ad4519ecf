# @package _global_
# QL as DQN on the MC network (Fig. 7 right) from 64x64 pixels, learning from each episode at its end (Algorithm 1's
# online episode buffer, no replay).
defaults:
  - grasp_shared
  - _self_
env:
  algo_settings: grasp_ql  # this file, for the check that env=grasp has settings for algo family ql
train:
  episodes: 6000
checkpoint:
  every: 500
algo:
  lr: 1.0e-4          # Adam; Table 2's 0.1 is a Q-table's SGD step
  update: minibatch   # random minibatches over the episode's transitions
  minibatch_size: 32  # an episode of 5-30 transitions gives 1 Adam step per epoch
  epochs: 2           # two passes per episode: without replay each transition is otherwise seen once
  target_update_interval: 100  # DQN's frozen target: a hard copy every 100 gradient steps (~50 episodes)
