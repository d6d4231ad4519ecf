# Gymnasium's FrozenLake (reach the goal within the step limit on slippery ice), stepped from its own transition table
# by a batched FiniteMDPEnv: the exact optimum and a learned table's exact success are known.
name: frozenlake
kwargs:
  map_name: 4x4       # 4x4 | 8x8
  is_slippery: true
  max_steps: null     # null: gymnasium's step limit (4x4: 100, 8x8: 200)
metric:               # the loop mask's notion of "the same state": the cell
  _target_: torchrl_lp.transforms.ExactMatch
  key: observation
