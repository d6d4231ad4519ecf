"""The paper's study, an application of the library that the library never imports: its rows, its claims, the sweeps
that run them over seeds (resumably, across sessions), the published runs under ``docs/runs/`` and the report built
from them alone (``docs/results.md``, the README's status table).

- :mod:`~torchrl_lp.study.sweep`: the rows of every env, planning, hydra sweeps, publishing and loading runs.
- :mod:`~torchrl_lp.study.cliff`: the cliff study's rows on the seed-batched tabular engine.
- :mod:`~torchrl_lp.study.report`: the claims and the report writers.
- :mod:`~torchrl_lp.study.figures`: the cliff study's figures.
"""
