"""Loop-Penalty losses: QL-LP (:class:`DQNLPLoss`), MC-LP (:class:`MCLPLoss`) and PPO-LP (:class:`ClipPPOLPLoss`).

Each is a TorchRL ``LossModule`` that reads the loop mask phi (key ``"loop_mask"``, ``set_keys(loop_mask=...)``)
written by ``torchrl_lp.transforms``' loop-mask transform, and equals its TorchRL base loss with ``loop_penalty=False``.
The three share :class:`~torchrl_lp.objectives.loop_penalty.LoopPenaltyLossMixin`; QL-LP and MC-LP are siblings under
:class:`~torchrl_lp.objectives.loop_penalty.QValueLPLoss`. Returns and value estimators are in
:mod:`~torchrl_lp.objectives.value`, the targets' and the tabular update rules' arithmetic in
:mod:`~torchrl_lp.objectives.functional`.
"""

from torchrl_lp.objectives.dqn import DQNLPLoss
from torchrl_lp.objectives.loop_penalty import (
    HALF_L2,
    LOOP_MASK_KEY,
    LoopMaskKeys,
    LoopPenaltyEstimatorMixin,
    LoopPenaltyLossMixin,
    QValueLPLoss,
    get_loop_mask,
)
from torchrl_lp.objectives.mc import MCLPLoss
from torchrl_lp.objectives.ppo import ClipPPOLPLoss
from torchrl_lp.objectives.value import LoopPenaltyTD0Estimator, MonteCarloReturnEstimator, monte_carlo_returns

__all__ = [
    "HALF_L2",
    "LOOP_MASK_KEY",
    "ClipPPOLPLoss",
    "DQNLPLoss",
    "LoopMaskKeys",
    "LoopPenaltyEstimatorMixin",
    "LoopPenaltyLossMixin",
    "LoopPenaltyTD0Estimator",
    "MCLPLoss",
    "MonteCarloReturnEstimator",
    "QValueLPLoss",
    "get_loop_mask",
    "monte_carlo_returns",
]
