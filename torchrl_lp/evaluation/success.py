"""Success-rate evaluation: run exactly N complete episodes with a (greedy) policy; Wilson confidence interval.

On a batched env each sub-env is given a fixed quota of episodes (N split as evenly as possible), runs exactly those
and then stops (no engine steps past its quota). Counting "the first N episodes to finish" instead would favour short
episodes, and so bias the success rate whenever episode length depends on the outcome (a cliff fall is quicker than
the safe path).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from torchrl_lp.evaluation.intervals import CONFIDENCE_ERR, wilson_interval

__all__ = ["SuccessEvaluation", "evaluate_success"]

POSITIVE_ERR = "{name} must be a positive integer, got {value!r}."


@dataclass(frozen=True)
class SuccessEvaluation:
    """The result of :func:`evaluate_success`.

    Attributes:
        success_rate: fraction of successful episodes.
        ci_low, ci_high: Wilson interval at ``confidence``.
        episodes: number of complete episodes counted.
        successes: number of successful episodes.
        mean_length: mean number of steps per episode.
        risky_success_fraction: fraction of the successful episodes that visited the risk area; None when the env
            emits no risk key or no episode succeeded.
        confidence: the interval's confidence level.
        frames: agent steps the evaluation asked the env for (all sub-envs together): exactly the counted episodes'
            steps, since a sub-env stops once its quota is met (``episodes * mean_length``).
    """

    success_rate: float
    ci_low: float
    ci_high: float
    episodes: int
    successes: int
    mean_length: float
    risky_success_fraction: float | None
    confidence: float
    frames: int


def _flat(tensordict: TensorDictBase, key: NestedKey, batch_numel: int) -> torch.Tensor | None:
    """``tensordict[key]`` as a flat bool tensor on the CPU, where the episode bookkeeping lives; None if absent."""
    value = tensordict.get(key, None)
    return None if value is None else value.reshape(batch_numel).bool().cpu()


@torch.no_grad()
def evaluate_success(
    env: EnvBase,
    policy,
    *,
    episodes: int,
    max_steps: int,
    success_key: NestedKey = "success",
    risk_key: NestedKey = "risk_area",
    confidence: float = 0.95,
    exploration_type: ExplorationType = ExplorationType.DETERMINISTIC,
) -> SuccessEvaluation:
    """Runs exactly ``episodes`` complete episodes of ``policy`` on ``env`` and measures the success rate.

    The env may be batched (``batch_size=[B]``, any number of batch dims); each step is one call for all sub-envs
    (one policy call, one ``env.step``). Sub-env ``i`` runs ``episodes // B (+1 for the first episodes % B)``
    episodes, all counted: a sub-env whose quota is met is neither reset nor stepped again (it is left out with
    TorchRL's partial-step mask ``"_step"``, which batched TorchRL envs and this project's engine envs honour; an env
    that ignores the mask computes those steps, and they are not counted), and the run stops once every quota is met. An
    episode succeeds if ``("next", success_key)`` is True on its last step (``("next", "reward") > 0`` when the env
    has no success key). An episode still running after ``max_steps`` steps is ended by a reset and counted as a
    failure, like an env's own timeout (truncation).

    Args:
        env: a TorchRL env emitting ``done`` (and ``success``, optionally ``risk_area``).
        policy: a callable writing ``"action"`` into the tensordict (e.g. a ``QValueActor``).

    Keyword Args:
        episodes (int): number of episodes to count.
        max_steps (int): per-episode step limit.
        success_key, risk_key (NestedKey): the env's success and risk-area keys.
        confidence (float): level of the Wilson interval. Defaults to 0.95.
        exploration_type: exploration mode of the policy. Defaults to deterministic (greedy).

    Returns:
        a :class:`SuccessEvaluation`.

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> from tensordict.nn import TensorDictModule
        >>> env = GymEnv("CliffWalking-v1", categorical_action_encoding=True)
        >>> _ = env.set_seed(0)
        >>> always_up = TensorDictModule(lambda obs: torch.zeros(obs.shape[:-1], dtype=torch.long),
        ...                              in_keys=["observation"], out_keys=["action"])
        >>> result = evaluate_success(env, always_up, episodes=2, max_steps=5)
        >>> result.success_rate, result.episodes, result.mean_length
        (0.0, 2, 5.0)
    """
    for name, value in (("episodes", episodes), ("max_steps", max_steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(POSITIVE_ERR.format(name=name, value=value))
    if not 0.0 < confidence < 1.0:
        raise ValueError(CONFIDENCE_ERR.format(confidence=confidence))
    n_envs = max(1, env.batch_size.numel())
    quota = torch.full((n_envs,), episodes // n_envs, dtype=torch.long)
    quota[: episodes % n_envs] += 1
    counted = torch.zeros(n_envs, dtype=torch.long)
    successes = 0
    total_length = 0
    frames = 0
    risky_successes = 0
    length = torch.zeros(n_envs, dtype=torch.long)

    with set_exploration_type(exploration_type):
        td = env.reset()
        risky = _flat(td, risk_key, n_envs)
        saw_risk_key = risky is not None
        if risky is None:
            risky = torch.zeros(n_envs, dtype=torch.bool)
        active = counted < quota
        while bool(active.any()):
            td = policy(td)
            if not bool(active.all()):  # TorchRL's partial-step mask: a sub-env whose quota is met takes no more steps
                td.set("_step", active.reshape(env.batch_size).to(env.device))
            td = env.step(td)
            step = td.get("next")
            frames += int(active.sum())
            length += active.long()
            done = _flat(step, "done", n_envs)
            success = _flat(step, success_key, n_envs)
            if success is None:
                success = step.get("reward").reshape(n_envs).cpu() > 0
            success = success & done
            step_risk = _flat(step, risk_key, n_envs)
            if step_risk is not None:
                saw_risk_key = True
                risky = risky | step_risk
            counts = active & (done | (length >= max_steps))
            successes += int((counts & success).sum())
            risky_successes += int((counts & success & risky).sum())
            total_length += int(length[counts].sum())
            counted += counts.long()
            active = counted < quota
            td = step_mdp(td).exclude("_step")
            # Reset exactly the sub-envs that finished an episode and still owe one (those past max_steps too, like a
            # truncation); a finished sub-env whose quota is met stays as it is and is stepped no more.
            restart = counts & active
            for key in env.done_keys:
                done_value = td.get(key)
                td.set(key, restart.to(done_value.device).reshape(done_value.shape))
            if bool(restart.any()):
                td = env.maybe_reset(td)
                length[restart] = 0
                reset_risk = _flat(td, risk_key, n_envs)
                risky = torch.where(restart, reset_risk if reset_risk is not None else False, risky)

    low, high = wilson_interval(successes, episodes, confidence=confidence)
    return SuccessEvaluation(
        success_rate=successes / episodes,
        ci_low=low,
        ci_high=high,
        episodes=episodes,
        successes=successes,
        mean_length=total_length / episodes,
        risky_success_fraction=risky_successes / successes if saw_risk_key and successes else None,
        confidence=confidence,
        frames=frames,
    )
