"""The ground floor that the envs and the exact analysis both stand on: finite MDPs with a success objective.

- :mod:`~torchrl_lp.mdp.finite_mdp`: :class:`FiniteMDP` (``from_cliff``, ``from_gymnasium``, ``from_table``) and
  :func:`as_finite_mdp`: the tables a batched env steps from and the oracles solve.
- :mod:`~torchrl_lp.mdp.cliff_layout`: the slip cliff-walk's ASCII layouts (:data:`DEFAULT_LAYOUT`,
  :func:`parse_layout`).
"""

from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, CliffLayout, parse_layout
from torchrl_lp.mdp.finite_mdp import FiniteMDP, as_finite_mdp

__all__ = ["CliffLayout", "DEFAULT_LAYOUT", "FiniteMDP", "as_finite_mdp", "parse_layout"]
