# @package _global_
# QL as DQN on the MC network (Fig. 7 right) from pixels, learning from each episode at its end (Algorithm 1's online
# episode buffer, no replay).
defaults:
  - doom_shared
  - _self_
env:
  algo_settings: doom_ql  # this file, for the check that env=doom has settings for algo family ql
algo:
  lr: 1.0e-4          # Adam; Table 2's 0.1 is a Q-table's SGD step
  update: minibatch   # random minibatches over the episode's transitions
  minibatch_size: 64
  epochs: 2           # two passes per episode: without replay each transition is otherwise seen once
  target_update_interval: 50  # hard target-network copy every 50 gradient steps (~10 episodes): DQN's frozen target
