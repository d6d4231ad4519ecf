"""Loop-Penalty masks for TorchRL: the functional core, similarity metrics, the transform and the success reward.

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
from .similarity import (
    EmbeddingBall,
    EpsilonBall,
    ExactMatch,
    GridCell,
    KeyedMetric,
    KeyFunction,
    PairwiseMetric,
    SimilarityMetric,
)

__all__ = [
    "functional",
    "LoopMaskTransform",
    "metric_loop_mask",
    "BinarySuccessReward",
    "SimilarityMetric",
    "KeyedMetric",
    "PairwiseMetric",
    "ExactMatch",
    "GridCell",
    "EpsilonBall",
    "KeyFunction",
    "EmbeddingBall",
]
