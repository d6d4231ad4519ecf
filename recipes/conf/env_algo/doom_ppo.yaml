# @package _global_
# PPO on the paper's PPO network (Fig. 7 left) from pixels; lr 1e-4, clip 0.1 and entropy 2e-4 stay the paper's.
defaults:
  - doom_shared
  - _self_
train:
  num_envs: 4         # 4 episodes per PPO batch: the advantage normalisation needs more than one episode's spread
algo:
  minibatch_size: 64  # a batch of 4 episodes (~100-1000 transitions) gives 2-16 minibatches per epoch
