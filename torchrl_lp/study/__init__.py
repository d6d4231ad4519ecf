"""The paper's study, an application of the library that the library never imports: its rows, its claims, the sweeps
that run them over seeds (resumably, across sessions), the published runs under ``docs/runs/`` and the report built
from them alone (``docs/results.md``, the README's status table).

- :mod:`~torchrl_lp.study.rows`: the row registry: every row of every env, its name, its row sets, and what it runs
  on either path (the recipe path's hydra overrides, the engine's ``TabularConfig``).
- :mod:`~torchrl_lp.study.claims`: the paper's claims, each naming its rows.
- :mod:`~torchrl_lp.study.published`: the published runs (``docs/runs/<env>/<row>/seed<k>.json``): write, publish, load.
- :mod:`~torchrl_lp.study.sweep`: the recipe path's sweeps: which runs are pending, and their hydra multiruns.
- :mod:`~torchrl_lp.study.cliff`: the cliff study's rows run on the seed-batched tabular engine, and its summary table.
- :mod:`~torchrl_lp.study.figures`: the study's figures (learning-curve bands per row, the cliff study's figures).
- :mod:`~torchrl_lp.study.report`: the report writers (``docs/results.md``, the README's status table), judging the
  claims.

Within the study, a module imports only modules listed above it.
"""
