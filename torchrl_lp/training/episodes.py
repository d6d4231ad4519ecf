"""Whole episodes from collector batches: the unit every LP update works on."""

from __future__ import annotations

from tensordict import TensorDictBase

from torchrl_lp.transforms.functional import episode_ids

__all__ = ["first_episodes"]

INCOMPLETE_ERR = (
    "first_episodes: rows {rows} hold no finished episode; the batch must be at least as long as the env's step limit "
    "(frames_per_batch >= num_envs * max_steps with reset_at_each_iter=True)."
)


def first_episodes(batch: TensorDictBase, *, done_key=("next", "done")) -> TensorDictBase:
    """The first episode of every row of a ``[B, T]`` batch whose rows each start with a reset, as one flat ``[N]``
    batch.

    With ``Collector(..., reset_at_each_iter=True, frames_per_batch=B * max_steps)`` every env's first episode ends
    within its row, so each iteration yields exactly one complete episode per env: unbiased (a short episode does not
    count twice) and independent of earlier iterations, which makes a resumed run continue exactly. What a row holds
    after its first episode is discarded.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> done = torch.tensor([[False, True, False], [False, False, True]]).unsqueeze(-1)
        >>> batch = TensorDict({"observation": torch.arange(6).reshape(2, 3), ("next", "done"): done}, [2, 3])
        >>> first_episodes(batch)["observation"]
        tensor([0, 1, 3, 4, 5])
    """
    done = batch.get(done_key).reshape(batch.shape)
    finished = done.any(-1)
    if not finished.all():
        rows = (~finished).reshape(-1).nonzero().squeeze(-1).tolist()
        raise ValueError(INCOMPLETE_ERR.format(rows=rows[:10]))
    ids = episode_ids(done)
    first = ids == ids[..., :1]
    return batch[first]
