# @package _global_
# PPO-LP on env=grasp: exactly grasp_ppo's settings (only algo.loop_penalty differs, from algo/ppo_lp.yaml).
defaults:
  - grasp_ppo
  - _self_
