# @package _global_
# MC-LP on env=grasp: exactly grasp_mc's settings (only algo.loop_penalty differs, from algo/mc_lp.yaml).
defaults:
  - grasp_mc
  - _self_
