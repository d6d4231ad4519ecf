# @package _global_
# PPO-LP on env=doom: exactly doom_ppo's settings (only algo.loop_penalty differs, from algo/ppo_lp.yaml).
defaults:
  - doom_ppo
  - _self_
