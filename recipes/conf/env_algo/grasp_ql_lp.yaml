# @package _global_
# QL-LP on env=grasp: exactly grasp_ql's settings (only algo.loop_penalty differs, from algo/ql_lp.yaml).
defaults:
  - grasp_ql
  - _self_
