"""Loop-Penalty masks for TorchRL: the functional core, similarity metrics, the transform, the success reward, and the
baselines' transforms (living and revisit penalties, time-aware inputs).

Installed as ``torchrl_lp.transforms`` (the top-level ``transforms/`` folder of the repository).

Examples:
    >>> import torch
    >>> from torchrl_lp.transforms import ExactMatch, LoopMaskTransform, functional
    >>> functional.loop_mask(torch.tensor([0, 1, 0, 2]), torch.tensor([False, False, False, True]))
    tensor([ True, False,  True,  True])
"""

from . import functional
from .loop_mask import LoopMaskTransform, metric_loop_mask
from .reward import BinarySuccessReward
from .shaping import LivingPenalty, RevisitPenalty
from .similarity import (
    EmbeddingBall,
    EpsilonBall,
    ExactMatch,
    GreedyLoops,
    GridCell,
    GridCellRevisits,
    KeyedMetric,
    KeyFunction,
    PairwiseMetric,
    SimilarityMetric,
)
from .time_aware import RemainingStepsFeature, TimeIndexedState

__all__ = [
    "functional",
    "LoopMaskTransform",
    "metric_loop_mask",
    "BinarySuccessReward",
    "LivingPenalty",
    "RevisitPenalty",
    "RemainingStepsFeature",
    "TimeIndexedState",
    "SimilarityMetric",
    "KeyedMetric",
    "PairwiseMetric",
    "ExactMatch",
    "GridCell",
    "GridCellRevisits",
    "GreedyLoops",
    "EpsilonBall",
    "KeyFunction",
    "EmbeddingBall",
]
