# @package _global_
# PPO on the paper's PPO network (Fig. 7 left) from pixels; lr 1e-4, clip 0.1 and entropy 2e-4 stay the paper's, and
# train.num_envs stays 1 (doom_shared), one episode per update.
defaults:
  - doom_shared
  - _self_
env:
  algo_settings: doom_ppo  # this file, for the check that env=doom has settings for algo family ppo
algo:
  minibatch_size: 64  # an episode of 30-262 transitions gives 1-5 minibatches per epoch (4 epochs)
