# @package _global_
# QL as DQN on the MC network (Fig. 7 right) from 64x64 pixels, learning from each episode at its end (Algorithm 1's
# online episode buffer, no replay).
defaults:
  - grasp_shared
  - _self_
train:
  episodes: 6000      # 0.27 s per episode, evaluations included (measured): ~27 min, plus ~2.5 min of final evaluation
checkpoint:
  every: 500          # every 500 episodes, ~1.5-2 min of training
algo:
  lr: 1.0e-4          # Adam; Table 2's 0.1 is a Q-table's SGD step
  update: minibatch   # random minibatches over the episode's transitions
  minibatch_size: 32  # an episode of 5-30 transitions gives 1 Adam step per epoch
  epochs: 2           # two passes per episode: without replay each transition is otherwise seen once
  target_update_interval: 100  # DQN's frozen target: a hard copy every 100 gradient steps (~50 episodes)
