# @package _global_
# MC on the paper's MC network (Fig. 7 right) from pixels: the neural-network counterparts of Table 2's tabular settings.
defaults:
  - doom_shared
  - _self_
env:
  algo_settings: doom_mc  # this file, for the check that env=doom has settings for algo family mc
algo:
  lr: 1.0e-4          # Adam; Table 2's 0.01 (a table's SGD step) diverges here: loss 0.003 -> 79 after one update (measured)
  update: minibatch   # random minibatches over the episode's transitions instead of one whole-episode step
  minibatch_size: 64  # a 30-260-step episode gives 1-5 Adam steps, each on decorrelated transitions
  epochs: 1           # each episode is learnt from once, as in Monte-Carlo control
