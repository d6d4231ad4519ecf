"""Loop-Penalty losses: QL-LP (:class:`DQNLPLoss`), MC-LP (:class:`MCLPLoss`) and PPO-LP (:class:`ClipPPOLPLoss`).

Each is a TorchRL ``LossModule`` that reads the loop mask phi (key ``"loop_mask"``, ``set_keys(loop_mask=...)``) written by
``torchrl_lp.transforms``' loop-mask transform, and equals its TorchRL base loss with ``loop_penalty=False``.
"""

from torchrl_lp.objectives._common import HALF_L2, LOOP_MASK_KEY, get_loop_mask
from torchrl_lp.objectives.dqn import DQNLPLoss, LoopPenaltyTD0Estimator
from torchrl_lp.objectives.mc import MCLPLoss, MonteCarloReturnEstimator, monte_carlo_returns
from torchrl_lp.objectives.ppo import ClipPPOLPLoss

__all__ = [
    "HALF_L2",
    "LOOP_MASK_KEY",
    "ClipPPOLPLoss",
    "DQNLPLoss",
    "LoopPenaltyTD0Estimator",
    "MCLPLoss",
    "MonteCarloReturnEstimator",
    "get_loop_mask",
    "monte_carlo_returns",
]
