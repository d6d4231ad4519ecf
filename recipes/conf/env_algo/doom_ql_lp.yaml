# @package _global_
# QL-LP on env=doom: exactly doom_ql's settings (only algo.loop_penalty differs, from algo/ql_lp.yaml).
defaults:
  - doom_ql
  - _self_
