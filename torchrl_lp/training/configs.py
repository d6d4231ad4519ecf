"""The hyper-parameters of one run's learner: one small dataclass per algorithm family, as CleanRL's ``Args``.

:class:`QLConfig`, :class:`MCConfig` and :class:`PPOConfig` each hold only their family's knobs (QL has no
``clip_epsilon``, PPO no ``target_update_interval``); the defaults are the paper's (Tables 2-3, Appendix A.3) and
those of ``torchrl_lp/recipes/conf/algo/<family>.yaml``. ``loop_penalty`` is a field of every family: ``algo=ql_lp`` is
``algo=ql algo.loop_penalty=true``, a hydra alias registered here (:data:`LP_ALIAS_SUFFIX`), so that the study's row
names and every saved run's ``algo.name`` keep working.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from torchrl_lp.objectives.functional import LOOP_MASK_ACTIONS, TABULAR_UPDATE_RULES

__all__ = [
    "AlgoConfig",
    "ValueConfig",
    "QLConfig",
    "MCConfig",
    "PPOConfig",
    "FAMILIES",
    "UPDATE_RULES",
    "LOOP_MASK_ACTIONS",
    "algo_name",
    "make_algo_config",
    "check_values",
]

#: How a value learner turns a batch of whole episodes into SGD steps (``algo.update``):
#: ``sequential``: Algorithm 1 taken literally, one step per transition in time order (a QL target reads the table as
#: the episode's earlier steps left it); ``episode_mean``: one step per episode, in which a Q-table's (state, action)
#: pair moves once by its mean error over the episode; ``minibatch``: ``epochs`` passes of random minibatches of
#: ``minibatch_size`` transitions over the whole batch (the neural networks' rule, and PPO's).
UPDATE_RULES = (*TABULAR_UPDATE_RULES, "minibatch")
#: ``algo=<family>_lp``: the family's config with ``loop_penalty: true``, named ``<family>_lp``.
LP_ALIAS_SUFFIX = "_lp"
BAD_VALUE_ERR = "Config error: {name} must be {rule}, got {value!r}."
UNKNOWN_KEY_ERR = (
    "Config error: algo.{key} is not a setting of the {family} family ({config}); its settings: {settings}."
)


def check_values(checks) -> None:
    """Raises :data:`BAD_VALUE_ERR` for the first ``(name, value, ok, rule)`` whose ``value`` is not a number (bools are
    not) or fails ``ok``."""
    for name, value, ok, rule in checks:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not ok(value):
            raise ValueError(BAD_VALUE_ERR.format(name=name, rule=rule, value=value))


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(BAD_VALUE_ERR.format(name=name, rule=f"one of {list(choices)}", value=value))


@dataclass(kw_only=True)
class AlgoConfig:
    """What every family has; build one of :class:`QLConfig`, :class:`MCConfig`, :class:`PPOConfig`."""

    family: ClassVar[str]
    #: Loop Penalty (Eqs. 9-11): the loop mask phi multiplies the family's target / advantage (False: the plain one).
    loop_penalty: bool = False
    #: The discount; 1.0 optimises the success rate itself (the recipe's top-level ``gamma``).
    gamma: float = 1.0
    #: The optimiser's step size: SGD on a Q-table, Adam on a network.
    lr: float
    #: Passes over each batch of episodes.
    epochs: int
    #: Transitions per minibatch of the ``minibatch`` rule (0: the whole batch at once).
    minibatch_size: int
    #: Networks: the gradient norm is clipped to this before each step.
    max_grad_norm: float = 10.0
    #: The remaining steps in the input: a table axis, or one more network input (``training.variants``).
    time_aware: bool = False
    #: A cost per step, subtracted from the reward.
    living_penalty: float = 0.0
    #: A cost per transition into a state already visited in the episode (by the loop mask's metric).
    revisit_penalty: float = 0.0

    def __post_init__(self):
        check_values([("algo.lr", self.lr, lambda v: v > 0, "> 0")])


@dataclass(kw_only=True)
class ValueConfig(AlgoConfig):
    """What QL and MC share: epsilon-greedy exploration of a Q-function and the update rule of a batch of episodes."""

    epochs: int = 1
    minibatch_size: int = 0
    #: Each episode's epsilon is drawn uniformly from [epsilon_low, epsilon_high].
    epsilon_low: float
    epsilon_high: float
    #: How a batch of episodes becomes SGD steps, one of :data:`UPDATE_RULES`.
    update: str = "episode_mean"
    #: One of :data:`LOOP_MASK_ACTIONS`: ``greedy``: LP masks only loops made entirely of greedy actions.
    loop_mask_actions: str = "all"
    #: > 0: epsilon falls linearly to 0 over this many training episodes (0: fixed).
    epsilon_decay_episodes: int = 0

    def __post_init__(self):
        super().__post_init__()
        _check_choice("algo.update", self.update, UPDATE_RULES)
        _check_choice("algo.loop_mask_actions", self.loop_mask_actions, LOOP_MASK_ACTIONS)


@dataclass(kw_only=True)
class QLConfig(ValueConfig):
    """Q-learning (QL-LP: Eq. 10): a Q-table, or DQN on a network.

    Examples:
        >>> QLConfig(loop_penalty=True).update, QLConfig().lr
        ('episode_mean', 0.1)
    """

    family: ClassVar[str] = "ql"
    lr: float = 0.1
    epsilon_low: float = 0.3
    epsilon_high: float = 0.3
    #: A network: hard target-network copies every N gradient steps (0: no target network).
    target_update_interval: int = 0


@dataclass(kw_only=True)
class MCConfig(ValueConfig):
    """Monte-Carlo control (MC-LP: Eq. 9): regress Q on the (loop-penalised) return.

    Examples:
        >>> MCConfig().lr, MCConfig().epsilon_high
        (0.01, 0.5)
    """

    family: ClassVar[str] = "mc"
    lr: float = 0.01
    epsilon_low: float = 0.0
    epsilon_high: float = 0.5


@dataclass(kw_only=True)
class PPOConfig(AlgoConfig):
    """Clipped PPO (PPO-LP: Eq. 11, the advantage times phi after normalisation).

    Examples:
        >>> PPOConfig(loop_penalty=True).clip_epsilon
        0.1
    """

    family: ClassVar[str] = "ppo"
    lr: float = 1e-4
    epochs: int = 4
    minibatch_size: int = 256
    #: The surrogate's clip range.
    clip_epsilon: float = 0.1
    #: The entropy bonus' weight.
    entropy_coeff: float = 2e-4
    #: GAE's lambda.
    gae_lambda: float = 0.95
    #: LP on the critic too: it regresses phi * return (Fig. 4), so a step into a loop gets a negative advantage.
    mask_value_target: bool = False
    #: Standardise the advantages per minibatch. With a {0, 1} reward and no success in the minibatch this blows value
    #: noise up to unit scale; unnormalised gamma-1 advantages already lie in [-1, 1].
    normalize_advantage: bool = True


#: The config class of each family (``algo.family``).
FAMILIES: dict[str, type[AlgoConfig]] = {config.family: config for config in (QLConfig, MCConfig, PPOConfig)}


def make_algo_config(family: str, **values: Any) -> AlgoConfig:
    """The config of ``family`` (:data:`FAMILIES`) with ``values`` (e.g. a recipe's ``algo`` keys and ``gamma``); an
    unknown family or a key that is not the family's setting is refused, naming it.

    Examples:
        >>> make_algo_config("ppo", lr=3e-4, loop_penalty=True).lr
        0.0003
        >>> make_algo_config("ql", clip_epsilon=0.2)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: Config error: algo.clip_epsilon is not a setting of the ql family (QLConfig); its settings: [...].
    """
    _check_choice("algo.family", family, tuple(FAMILIES))
    config = FAMILIES[family]
    settings = [field.name for field in dataclasses.fields(config)]
    for key in values:
        if key not in settings:
            raise ValueError(UNKNOWN_KEY_ERR.format(key=key, family=family, config=config.__name__, settings=settings))
    return config(**values)


def algo_name(family: str, loop_penalty: bool) -> str:
    """A run's ``algo.name`` (its run directory's and results.json's ``algo``): ``ql``, or ``ql_lp`` with LP however
    it was asked for (``algo=ql_lp`` or ``algo=ql algo.loop_penalty=true``).

    Examples:
        >>> algo_name("ql", True), algo_name("ppo", False)
        ('ql_lp', 'ppo')
    """
    return family + LP_ALIAS_SUFFIX if loop_penalty else family


def _register_lp_aliases() -> None:
    """For hydra, on import (before any compose): ``algo=<family>_lp``, the recipes' ``conf/algo/<family>.yaml`` with
    ``loop_penalty: true``, and the ``algo_name`` resolver of its ``name: ${algo_name:${.family},${.loop_penalty}}``."""
    OmegaConf.register_new_resolver("algo_name", algo_name, replace=True)
    store = ConfigStore.instance()
    for family in FAMILIES:
        store.store(
            group="algo", name=family + LP_ALIAS_SUFFIX, node={"defaults": [family, "_self_"], "loop_penalty": True}
        )


_register_lp_aliases()
