# @package _global_
# MC-LP on env=doom: exactly doom_mc's settings (only algo.loop_penalty differs, from algo/mc_lp.yaml).
defaults:
  - doom_mc
  - _self_
