"""The paper's claims that the study checks, each on one env and naming its rows exactly (:mod:`torchrl_lp.study.rows`);
:func:`torchrl_lp.study.report.judge_claim` judges them on the published runs."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_lp.study.rows import Row, row_name

__all__ = ["CLAIMS", "Claim"]


@dataclass(frozen=True)
class Claim:
    """A claim of the paper, checked on one env: ``row`` beats every row of ``baselines`` (or, with ``baselines``
    empty, reaches the exact optimum on every seed). On the cliff the rows are the seed-batched engine's
    (``torchrl_lp.tabular``, Algorithm 1's sequential update, 20 seeds), elsewhere the recipe path's.

    Examples:
        >>> first = CLAIMS[0]
        >>> first.env, first.row, first.baselines
        ('cliff', 'ql_lp_gamma1.0_eps0.3_ep1000', ('ql_gamma1.0_eps0.3_ep1000',))
    """

    env: str
    text: str
    row: str
    baselines: tuple[str, ...] = ()


def _cliff(family: str, gamma: float, episodes: int, *, loop_penalty: bool = False, greedy_loops: bool = False) -> str:
    """The engine's cliff row at epsilon 0.3 and ``episodes`` training episodes."""
    return row_name(
        Row(family, loop_penalty=loop_penalty, gamma=gamma, greedy_loops=greedy_loops, epsilon=0.3, episodes=episodes)
    )


def _cliff_claims(episodes: int) -> tuple[Claim, ...]:
    at = f" ({episodes} episodes)"
    ql_lp = _cliff("ql", 1.0, episodes, loop_penalty=True)
    return (
        Claim("cliff", "At gamma 1, LP cures looping: QL-LP beats QL" + at, ql_lp, (_cliff("ql", 1.0, episodes),)),
        Claim(
            "cliff",
            "LP beats discounting: QL-LP beats QL at gamma < 1" + at,
            ql_lp,
            tuple(_cliff("ql", g, episodes) for g in (0.6, 0.9, 0.99, 0.999)),
        ),
        Claim(
            "cliff",
            "MC-LP beats MC at gamma 1" + at,
            _cliff("mc", 1.0, episodes, loop_penalty=True),
            (_cliff("mc", 1.0, episodes),),
        ),
        Claim("cliff", "QL-LP reaches the optimal success rate" + at, ql_lp),
    )


CLAIMS = (
    *_cliff_claims(1000),
    *_cliff_claims(10000),
    # This project's variant (torchrl_lp.training.variants): the mask only on loops made of greedy actions.
    Claim(
        "cliff",
        "QL-LP on greedy loops only reaches the optimal success rate (10000 episodes)",
        _cliff("ql", 1.0, 10000, loop_penalty=True, greedy_loops=True),
    ),
    Claim("doom", "MC-LP beats MC at gamma 1", "mc_lp_gamma1.0", ("mc_gamma1.0",)),
    Claim("doom", "MC-LP beats discounted MC", "mc_lp_gamma1.0", ("mc_gamma0.9",)),
    # This project's metric and the finite-horizon baseline (the study's rows; not claims of the paper).
    Claim(
        "doom",
        "MC-LP with a revisit metric (turning in place is no loop) beats MC at gamma 1",
        "mc_lp_cellrevisits_gamma1.0",
        ("mc_gamma1.0",),
    ),
    Claim("doom", "Time-aware MC at gamma 1 beats MC at gamma 1", "mc_time_gamma1.0", ("mc_gamma1.0",)),
    Claim("grasp", "PPO-LP (Eq. 11) beats PPO at gamma 1", "ppo_lp_eq11_gamma1.0", ("ppo_gamma1.0",)),
    Claim("grasp", "PPO-LP (Eq. 11) beats discounted PPO", "ppo_lp_eq11_gamma1.0", ("ppo_gamma0.7",)),
    Claim(
        "grasp",
        "PPO-LP with the masked critic (this project's extension) beats PPO at gamma 1 and discounted PPO",
        "ppo_lp_maskedcritic_gamma1.0",
        ("ppo_gamma1.0", "ppo_gamma0.7"),
    ),
    Claim("grasp", "Time-aware PPO at gamma 1 beats PPO at gamma 1", "ppo_time_gamma1.0", ("ppo_gamma1.0",)),
)
