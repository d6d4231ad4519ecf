# @package _global_
# PPO on the paper's PPO network (Fig. 7 left) from 64x64 pixels; lr 1e-4, clip 0.1, entropy 2e-4, 4 epochs stay the
# algo defaults (the paper's).
defaults:
  - grasp_shared
  - _self_
env:
  algo_settings: grasp_ppo  # this file, for the check that env=grasp has settings for algo family ppo
train:
  episodes: 3000
  # 4 episodes per PPO batch: with a success rate of a few % at the start, a batch of one episode rarely holds a
  # success, 4 do more often. The 4 PyBullet clients step in one BatchedGraspEnv in this process, one policy call
  # per step for all 4.
  num_envs: 4
eval:
  every: 10           # every 10 updates = 40 training episodes, as in grasp_shared for one env
checkpoint:
  every: 50           # every 200 episodes
algo:
  minibatch_size: 32  # a batch of 4 episodes (~60-120 transitions) gives 2-4 Adam steps per epoch
  # Raw advantages: standardising a 32-transition minibatch without a success in it blows value noise up to unit
  # scale; with gamma 1 and a {0, 1} reward they already lie in [-1, 1]. Measured in state mode (2000 episodes, training
  # success from random starts, first -> last 200 episodes): PPO gamma 0.7 0.07 -> 0.20 unnormalised, 13 % at best
  # normalised.
  normalize_advantage: false
  # PPO-LP (loop_penalty: true) puts LP on the critic too (Fig. 4: the state value times phi): the critic regresses
  # phi * return, so states inside loops are worth 0 and a step into a loop gets a negative advantage. With the
  # advantage mask alone (Eq. 11), loop steps get no gradient at all and the policy drifts into loops: measured in
  # state mode (2000 episodes), training success 0.05 -> 0.00 with the advantage mask alone, 0.07 -> 0.16 with the
  # critic's target masked too.
  mask_value_target: ${algo.loop_penalty}
