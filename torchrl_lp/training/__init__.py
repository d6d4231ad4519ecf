"""Training: readable loops over whole episodes for QL, MC and PPO, with and without Loop Penalty.

:func:`train` is what ``recipes/train.py`` calls: collect one episode per env with a TorchRL collector
(:func:`~torchrl_lp.training.collectors.make_collector`: in-process, worker processes or Ray), attach loop masks with
:class:`~torchrl_lp.transforms.LoopMaskTransform`, update, evaluate, log, checkpoint.
:mod:`~torchrl_lp.training.variants` holds the study's baselines and LP variants (``algo`` keys);
:mod:`~torchrl_lp.training.configs` the per-family hyper-parameters (:class:`QLConfig`, :class:`MCConfig`,
:class:`PPOConfig`). The paper's study, which uses this package and is never imported by it, is
:mod:`torchrl_lp.study`.
"""

from torchrl_lp.training.algorithms import PPOLearner, ValueLearner, make_learner
from torchrl_lp.training.checkpoint import load_checkpoint, save_checkpoint
from torchrl_lp.training.collectors import COLLECTORS, make_collector
from torchrl_lp.training.configs import FAMILIES, AlgoConfig, MCConfig, PPOConfig, QLConfig, make_algo_config
from torchrl_lp.training.episodes import first_episodes
from torchrl_lp.training.exploration import EpisodeEpsilonGreedy
from torchrl_lp.training.loop import train, validate_config
from torchrl_lp.training.tasks import TASKS, Task, make_task

__all__ = [
    "AlgoConfig",
    "COLLECTORS",
    "EpisodeEpsilonGreedy",
    "FAMILIES",
    "MCConfig",
    "PPOConfig",
    "QLConfig",
    "PPOLearner",
    "TASKS",
    "Task",
    "ValueLearner",
    "first_episodes",
    "load_checkpoint",
    "make_algo_config",
    "make_collector",
    "make_learner",
    "make_task",
    "save_checkpoint",
    "train",
    "validate_config",
]
