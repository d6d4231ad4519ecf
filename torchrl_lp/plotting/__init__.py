"""Figures of the library, drawn with matplotlib on the Agg canvas (no display needed): importing an env never needs
matplotlib.

- :mod:`~torchrl_lp.plotting.grid`: :func:`~torchrl_lp.plotting.grid.plot_value_heatmap` and
  :func:`~torchrl_lp.plotting.grid.plot_trajectories` on grid layouts (the cliff, FrozenLake).
- :mod:`~torchrl_lp.plotting.curves`: learning curves of one run and of several.
- :mod:`~torchrl_lp.plotting.doom`: the Doom map sketch and observations (``python -m torchrl_lp.plotting.doom docs``).
- :mod:`~torchrl_lp.plotting.grasp`: the grasp env's observation figure (``python -m torchrl_lp.plotting.grasp PATH``).

The study's own figures (learning-curve bands per row, the cliff study's figures) are in :mod:`torchrl_lp.study`.
"""
