# The slip cliff-walk (the paper's Fig. 1): exact optimum known.
name: cliff
kwargs:
  layout: null        # null: the paper's reconstructed map (torchrl_lp.envs.cliff.DEFAULT_LAYOUT)
  p_slip: 0.1
  max_steps: 30
metric:               # the loop mask's notion of "the same state": the cell
  _target_: torchrl_lp.transforms.ExactMatch
  key: observation
