"""Exact messages, dtypes, devices and edge cases of the transforms (metrics, BinarySuccessReward, the loop-mask
transform, the shaping and time transforms) that mutation testing (``make mutate``, docs/mutation.md) showed no test
pinned."""

import math
import re
from fractions import Fraction

import pytest
import torch
from conftest import brute_force_loop_mask
from tensordict import TensorDict
from test_loop_mask_transform import _steps
from torchrl.data import Bounded, Composite, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.envs import Compose, GymEnv, PermuteTransform, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_lp.envs import SlipCliffEnv
from torchrl_lp.transforms import (
    BinarySuccessReward,
    EmbeddingBall,
    EpsilonBall,
    ExactMatch,
    GreedyLoops,
    GridCell,
    GridCellRevisits,
    KeyFunction,
    LivingPenalty,
    LoopMaskTransform,
    RemainingStepsFeature,
    RevisitPenalty,
    TimeIndexedState,
    metric_loop_mask,
)
from torchrl_lp.transforms.functional import loop_mask, loop_mask_pairwise
from torchrl_lp.transforms.shaping import revisited_steps
from torchrl_lp.transforms.similarity import revisit_keys
from torchrl_lp.transforms.time_aware import remaining_steps

# ------------------------------------------------------------------------------------------------------- GridCell


def test_grid_cell_cells_are_int64_floor_of_offset_positions():
    metric = GridCell("position", [0.5, 2.0], origin=[0.25, -1.0])
    td = TensorDict({"position": torch.tensor([[0.74, 0.9], [0.76, -1.0], [-0.3, 3.1]], dtype=torch.float32)}, [3])
    cells = metric.cells(td)
    assert cells.dtype == torch.int64 and cells.tolist() == [[0, 0], [1, 0], [-2, 2]]
    assert metric.cell_size.dtype == metric.origin.dtype == torch.float64
    scalar = TensorDict({"position": torch.tensor([0.1, 1.1, 2.5])}, [3])  # one value per step: a trailing dim is added
    assert GridCell("position", 1.0).cells(scalar).tolist() == [[0], [1], [2]]
    # float64 positions closer than float32 can tell apart still fall in their own cells
    fine = TensorDict({"position": torch.tensor([1.0 - 1e-12, 1.0], dtype=torch.float64)}, [2])
    assert GridCell("position", 1.0).cells(fine).squeeze(-1).tolist() == [0, 1]


def test_grid_cell_keys_of_an_empty_batch_and_bad_cell_size():
    empty = TensorDict({"position": torch.zeros(0, 2)}, [0])
    keys = GridCell("position", 1.0).keys(empty)
    assert keys.shape == (0,) and keys.dtype == torch.int64
    with pytest.raises(ValueError, match=r"cell_size must be finite and > 0, got \[1.0, -2.0\]"):
        GridCell("position", [1.0, -2.0])


# --------------------------------------------------------------------------------------------------- ball metrics


def test_ball_metrics_eps_error_names_the_metric_and_value_and_default_norm_is_euclidean():
    with pytest.raises(ValueError, match=r"^EpsilonBall: eps must be finite and > 0, got -1.0\.$"):
        EpsilonBall("x", -1.0)
    with pytest.raises(ValueError, match=r"^EmbeddingBall: eps must be finite and > 0, got inf\.$"):
        EmbeddingBall(torch.nn.Flatten(), in_keys=["x"], eps=float("inf"))
    a, b = torch.tensor([[[0.0, 0.0]]]), torch.tensor([[[0.6, 0.6]]])  # L2 0.85, L3 0.756, L1 1.2
    assert EpsilonBall("x", 0.8).p == 2.0 and not EpsilonBall("x", 0.8).similar(a, b).item()
    assert EpsilonBall("x", 0.8, p=3.0).similar(a, b).item()
    assert EmbeddingBall(torch.nn.Flatten(), in_keys=["x"], eps=0.8).p == 2.0


def test_embedding_ball_flattens_batch_dims_only_and_checks_the_embedding():
    seen = []

    def embed(x):
        seen.append(tuple(x.shape))
        return x.reshape(x.shape[0], -1).double()

    td = TensorDict({"x": torch.ones(2, 3, 4, 5)}, [2, 3])
    states = EmbeddingBall(embed, in_keys=["x"], eps=1.0).states(td)
    assert seen == [(6, 4, 5)] and states.shape == (2, 3, 20) and states.dtype == torch.float32
    with pytest.raises(ValueError, match=re.escape("the embedding must return a tensor of shape [6, D], got (6,).")):
        EmbeddingBall(lambda x: x.reshape(6, -1).sum(-1), in_keys=["x"], eps=1.0).states(td)
    with pytest.raises(ValueError, match=re.escape("shape [6, D], got (3, 40).")):
        EmbeddingBall(lambda x: x.reshape(3, -1), in_keys=["x"], eps=1.0).states(td)


def test_key_function_returns_int64_and_its_error_names_shape_and_dtype():
    td = TensorDict({"x": torch.tensor([1, 2, 3], dtype=torch.int32)}, [3])
    keys = KeyFunction(lambda x: x % 2, in_keys=["x"]).keys(td)
    assert keys.dtype == torch.int64 and keys.tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match=re.escape("integer keys of shape (3,), got (3, 1) with dtype torch.int32")):
        KeyFunction(lambda x: x.unsqueeze(-1), in_keys=["x"]).keys(td)


# ---------------------------------------------------------------------------------------------- BinarySuccessReward


def test_binary_success_reward_errors_name_keys_and_shapes():
    t = BinarySuccessReward(success_key="goal", reward_key="r")
    with pytest.raises(KeyError, match=r"no 'goal' entry"):
        t(TensorDict({"next": {"r": torch.zeros(2, 1)}}, [2]))
    with pytest.raises(ValueError, match=re.escape("'goal' has shape (2,), the reward 'r' has shape (2, 1).")):
        t(TensorDict({"next": {"r": torch.zeros(2, 1), "goal": torch.ones(2, dtype=torch.bool)}}, [2]))
    with pytest.raises(KeyError, match=r"no 'goal' entry"):
        t.transform_observation_spec(Composite(success=Bounded(0, 1, shape=(1,), dtype=torch.bool)))
    without_reward = t(TensorDict({"next": {"goal": torch.tensor([[True], [False]])}}, [2]))  # written even if absent
    assert without_reward["next", "r"].tolist() == [[1.0], [0.0]] and without_reward["next", "r"].dtype == torch.float32


def test_binary_success_reward_spec_is_float32_in_0_1_on_the_old_device():
    spec = Composite(reward=Bounded(-5.0, 5.0, shape=(1,), dtype=torch.float64, device="cpu"))
    out = BinarySuccessReward().transform_reward_spec(spec)["reward"]
    assert out.dtype == torch.float32 and out.device == torch.device("cpu") and out.shape == (1,)
    assert out.space.low.item() == 0.0 and out.space.high.item() == 1.0


# ---------------------------------------------------------------------------------------------- the loop mask


def test_metric_loop_mask_of_one_step_and_of_an_empty_batch():
    one = TensorDict({"observation": torch.tensor([3])}, [1])
    assert metric_loop_mask(ExactMatch("observation"), one, torch.tensor([True])).tolist() == [True]
    empty = metric_loop_mask(
        ExactMatch("observation"), TensorDict({"observation": torch.zeros(0)}, [0]), torch.zeros(0, dtype=torch.bool)
    )
    assert empty.shape == (0,) and empty.dtype == torch.bool


@pytest.mark.parametrize("chunk_size", [1, 3])
def test_chunk_size_reaches_the_pairwise_path(chunk_size, monkeypatch):
    import torchrl_lp.transforms.loop_mask as module

    seen = []
    real = module.loop_mask_pairwise
    monkeypatch.setattr(
        module, "loop_mask_pairwise", lambda *a, chunk_size: seen.append(chunk_size) or real(*a, chunk_size=chunk_size)
    )
    obs = torch.tensor([[0.0], [1.0], [0.05], [3.0], [1.02]])
    done = torch.tensor([False, False, False, False, True])
    rows = TensorDict({"observation": obs, ("next", "done"): done.unsqueeze(-1)}, [5])
    phi = LoopMaskTransform(EpsilonBall("observation", 0.1), chunk_size=chunk_size)(rows)["loop_mask"].squeeze(-1)
    expected = brute_force_loop_mask(obs.squeeze(-1).tolist(), done.tolist(), lambda a, b: abs(a - b) <= 0.1)
    assert phi.tolist() == expected and seen == [chunk_size]


def test_rows_error_lists_the_unfinished_rows_and_names_both_keys():
    done = torch.ones(12, 2, 1, dtype=torch.bool)
    done[:, -1] = False  # twelve unfinished rows: the message lists the first ten
    rows = TensorDict({"observation": torch.zeros(12, 2), ("next", "done"): done}, [12, 2])
    message = (
        re.escape("rows [0, 1, 2, 3, 4, 5, 6, 7, 8, 9] end with an unfinished episode (('next', 'done') is False")
        + r".*no trajectory ids \('collector', 'traj_ids'\)"
    )
    with pytest.raises(ValueError, match=message):
        LoopMaskTransform(ExactMatch("observation"))(rows)


# ------------------------------------------------------------------------------------------------ functional core


def test_pairwise_errors_name_the_shapes_and_values():
    done = torch.tensor([False, True])
    same = lambda a, b: torch.cdist(a, b) <= 0.1  # noqa: E731
    with pytest.raises(
        ValueError, match=re.escape("states' leading dims must have the shape of done (2,), got (3, 1).")
    ):
        loop_mask_pairwise(torch.zeros(3, 1), done, same)
    with pytest.raises(ValueError, match=re.escape("chunk_size must be a positive integer, got 0.")):
        loop_mask_pairwise(torch.zeros(2, 1), done, same, chunk_size=0)
    with pytest.raises(
        ValueError,
        match=re.escape("must return a bool tensor of shape (1, 2, 1), got (1, 2, 1) with dtype torch.float32"),
    ):
        loop_mask_pairwise(torch.zeros(2, 1), done, lambda a, b: torch.cdist(a, b))


def test_reprs_and_env_entry_points():
    assert repr(ExactMatch("obs")) == "ExactMatch(in_keys=['obs'])"
    t = LoopMaskTransform(ExactMatch("obs"), out_key="phi", strict=True)
    assert repr(t) == "LoopMaskTransform(metric=ExactMatch(in_keys=['obs']), out_key='phi', strict=True)"
    td = TensorDict({"obs": torch.zeros(1)}, [1])
    for entry in (lambda: t._call(td), lambda: t._reset(td, td)):
        with pytest.raises(ValueError, match=re.escape(LoopMaskTransform.ENV_ERR)):
            entry()


def test_epsilon_ball_states_flatten_features_as_float32_and_reject_non_finite():
    td = TensorDict({"x": torch.arange(12, dtype=torch.float64).reshape(2, 3, 2)}, [2])
    states = EpsilonBall("x", 0.5).states(td)
    assert states.shape == (2, 6) and states.dtype == torch.float32 and states[1, 0].item() == 6.0
    td["x"][1, 2, 1] = float("nan")
    with pytest.raises(ValueError, match=re.escape("EpsilonBall: entry 'x' holds NaN or inf values")):
        EpsilonBall("x", 0.5).states(td)


def test_binary_success_reward_keys_and_a_nested_success_flag():
    t = BinarySuccessReward(success_key=("agent", "success"))
    assert t.in_keys == [("agent", "success")] and t.out_keys == ["reward"]
    spec = Composite(agent=Composite(success=Bounded(0, 1, shape=(1,), dtype=torch.bool)))
    assert t.transform_observation_spec(spec) is spec


def test_grid_cell_of_scalar_positions_in_a_two_dim_batch():
    td = TensorDict({"position": torch.tensor([[0.5, 1.5, 2.5], [3.5, 4.5, 5.5]])}, [2, 3])
    cells = GridCell("position", 1.0).cells(td)
    assert cells.shape == (2, 3, 1) and cells.squeeze(-1).tolist() == [[0, 1, 2], [3, 4, 5]]


def test_loop_mask_constructor_errors_and_custom_done_key():
    with pytest.raises(TypeError, match=r"KeyedMetric or a PairwiseMetric, got function\."):
        LoopMaskTransform(lambda td: td)
    with pytest.raises(TypeError, match=r"dtype must be torch.bool or a floating dtype, got torch.int64\."):
        LoopMaskTransform(ExactMatch("obs"), dtype=torch.int64)
    for bad in (True, 2.5, -1):
        with pytest.raises(ValueError, match=rf"max_pending_transitions must be a positive integer, got {bad!r}\."):
            LoopMaskTransform(ExactMatch("obs"), max_pending_transitions=bad)
    with pytest.raises(ValueError, match=re.escape("accepted: ['loop_mask', 'done', 'traj_ids', 'padding_mask'].")):
        LoopMaskTransform(ExactMatch("obs")).set_keys(nope="x")
    td = TensorDict({"obs": torch.tensor([1, 2, 1, 3]), "end": torch.tensor([False, False, False, True])}, [4])
    t = LoopMaskTransform(ExactMatch("obs"), done_key="end")
    assert t.in_keys == ["obs", "end"] and t(td)["loop_mask"].squeeze(-1).tolist() == [True, False, True, True]


def test_loop_mask_state_dict_round_trip_without_pending_and_missing_keys():
    t = LoopMaskTransform(ExactMatch("obs"))
    t(TensorDict({"obs": torch.tensor([1, 2, 1]), ("next", "done"): torch.tensor([[False], [False], [True]])}, [3]))
    restored = LoopMaskTransform(ExactMatch("obs"))
    restored.load_state_dict(t.state_dict())
    assert (
        restored.pending_transitions == 0 and restored.processed_transitions == 3 and restored.masked_transitions == 1
    )
    with pytest.raises(RuntimeError, match=r"Missing key\(s\) in state_dict: .*ended_ids"):
        LoopMaskTransform(ExactMatch("obs")).load_state_dict({})


# ------------------------------------------------------------------------------- devices and the default dtype


def test_outputs_follow_their_inputs_device_not_the_default_device():
    """What the metrics, shaping functions and spec transforms create follows their inputs' device, not torch's default
    device (``torch.set_default_device("cuda")`` with CPU data); the meta device stands in for a second device."""
    keys, done = torch.tensor([4, 4, 5, 4]), torch.tensor([False, False, False, True])
    no_steps = torch.zeros(2, 0, dtype=torch.int64), torch.zeros(2, 0, dtype=torch.bool)
    grid, empty = GridCell("position", 1.0), TensorDict({"position": torch.zeros(0, 2)}, [0])
    reward_specs = [Composite(reward=Bounded(-5.0, 5.0, shape=(1,), dtype=torch.float64)) for _ in range(2)]
    image = Composite(
        pixels=Bounded(0, 255, shape=(4, 4, 3), dtype=torch.uint8),
        vector=Unbounded(shape=(2,)),
        observation=SlipCliffEnv().observation_spec["observation"],
    )
    feature = RemainingStepsFeature(max_steps=30, in_keys=["pixels", "vector"])
    with torch.device("meta"):
        tensors = [grid.keys(empty), revisit_keys(keys, done), revisited_steps(keys, done), revisited_steps(*no_steps)]
        specs = [
            BinarySuccessReward().transform_reward_spec(reward_specs[0])["reward"],
            LivingPenalty(cost=0.1).transform_reward_spec(reward_specs[1])["reward"],
            *feature.transform_observation_spec(image.clone()).values(),
            TimeIndexedState(max_steps=30).transform_observation_spec(image.clone())["observation_time"],
        ]
    assert [t.device.type for t in tensors] == ["cpu"] * 4
    assert [spec.device.type for spec in specs] == ["cpu"] * 6


def test_binary_success_reward_spec_is_float32_like_its_reward_under_a_float64_default_dtype():
    torch.set_default_dtype(torch.float64)
    try:
        spec = BinarySuccessReward().transform_reward_spec(Composite(reward=Unbounded(shape=(1,))))["reward"]
    finally:
        torch.set_default_dtype(torch.float32)
    assert spec.dtype == torch.float32  # the dtype _reward_from writes


# --------------------------------------------------------------------------------------- messages and bounds


def test_loop_mask_messages_name_the_batch_keys_and_shapes():
    t = LoopMaskTransform(ExactMatch("observation"))
    with pytest.raises(
        ValueError,
        match=re.escape(
            "LoopMaskTransform: 'batch' must have shape [N] or [B, T] (the batch shape, optionally with a trailing 1), "
            "got [] (a single step)."
        ),
    ):
        t(TensorDict({"observation": torch.tensor(1), ("next", "done"): torch.tensor([True])}, []))
    with pytest.raises(KeyError) as missing:
        t(TensorDict({"observation": torch.zeros(2), ("next", "reward"): torch.zeros(2, 1)}, [2]))
    assert missing.value.args[0] == (
        "LoopMaskTransform: the batch has no done entry ('next', 'done') "
        "(its keys: [\"('next', 'reward')\", 'next', 'observation'])."
    )
    with pytest.raises(
        ValueError,
        match=re.escape(
            "('next', 'done') must have shape [3] (the batch shape, optionally with a trailing 1), got [3, 2]."
        ),
    ):
        t(TensorDict({"observation": torch.zeros(3), ("next", "done"): torch.ones(3, 2, dtype=torch.bool)}, [3]))
    with pytest.raises(
        TypeError, match=re.escape("LoopMaskTransform: metric must be a KeyedMetric or a PairwiseMetric, got object.")
    ):
        metric_loop_mask(object(), TensorDict({"observation": torch.zeros(2)}, [2]), torch.tensor([False, True]))


def _open_trajectories(count, traj_key=("collector", "traj_ids")):
    """``count`` one-step trajectories that have not ended, ids 0 .. count - 1."""
    steps = _steps(list(range(count)), [False] * count, list(range(count)))
    return steps.rename_key_(("collector", "traj_ids"), traj_key) if traj_key != ("collector", "traj_ids") else steps


def test_trajectory_messages_list_ten_ids_and_name_the_keys():
    ten = "[0, 1, 2, 3, 4, 5, 6, 7, 8, 9]"
    with pytest.raises(ValueError, match=re.escape(f"trajectories {ten} have not ended in this batch")):
        LoopMaskTransform(ExactMatch("observation"), strict=True)(_open_trajectories(11))
    with pytest.raises(
        RuntimeError,
        match=re.escape(
            f"11 transitions of unfinished trajectories {ten} are held back, more than max_pending_transitions=10. "
            "Their envs never signal 'end'"
        ),
    ):
        LoopMaskTransform(ExactMatch("observation"), done_key="end", max_pending_transitions=10)(
            _open_trajectories(11).rename_key_(("next", "done"), "end")
        )
    t = LoopMaskTransform(ExactMatch("observation"), traj_key="episode")
    ended = _open_trajectories(11, "episode")
    ended["next", "done"][:] = True
    t(ended.clone())
    with pytest.raises(
        ValueError,
        match=re.escape(
            f"trajectory id(s) {ten} continue after their episode ended (a trajectory id "
            "that goes back to an earlier episode). Every episode needs its own id under 'episode'."
        ),
    ):
        t(ended)
    # Within one batch: an id whose episode ends before its last step (ids 3 .. 13 end twice, id 0 once).
    ids = [0, *range(3, 14), *range(3, 14)]
    twice = TensorDict(
        {
            "observation": torch.zeros(len(ids)),
            ("next", "done"): torch.ones(len(ids), 1, dtype=torch.bool),
            "episode": torch.tensor(ids),
        },
        [len(ids)],
    )
    with pytest.raises(
        ValueError,
        match=re.escape(
            "trajectory id(s) [3, 4, 5, 6, 7, 8, 9, 10, 11, 12] continue after their episode "
            "ended (a trajectory id that goes back to an earlier episode). Every episode needs "
            "its own id under 'episode'."
        ),
    ):
        LoopMaskTransform(ExactMatch("observation"), traj_key="episode")(twice)


def test_the_default_pending_bound_is_a_million_transitions():
    n = 1_000_001
    endless = TensorDict(
        {
            "observation": torch.zeros(n, dtype=torch.int64),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("collector", "traj_ids"): torch.zeros(n, dtype=torch.int64),
        },
        [n],
    )
    with pytest.raises(
        RuntimeError, match="1000001 transitions of unfinished trajectories .* max_pending_transitions=1000000"
    ):
        LoopMaskTransform(ExactMatch("observation"))(endless)


class ChunkRecorder(EpsilonBall):
    """An epsilon ball that records how many steps i each ``similar`` call compares (the pairwise path's chunks)."""

    def __init__(self, key, eps):
        super().__init__(key, eps)
        self.chunks = []

    def similar(self, a, b):
        self.chunks.append(a.shape[1])
        return super().similar(a, b)


def test_the_default_chunk_is_256_steps_through_every_entry_point():
    done = torch.zeros(300, dtype=torch.bool)
    done[-1] = True
    td = TensorDict({"x": torch.arange(300.0).unsqueeze(-1), ("next", "done"): done.unsqueeze(-1)}, [300])
    metric = ChunkRecorder("x", 0.1)
    loop_mask_pairwise(metric.states(td), done, metric.similar)
    metric_loop_mask(metric, td, done)
    LoopMaskTransform(metric)(td)
    assert metric.chunks == [256, 44] * 3


def test_a_state_dict_with_an_unknown_entry_is_refused_by_name():
    state = LoopMaskTransform(ExactMatch("obs")).state_dict()
    with pytest.raises(RuntimeError, match=r"Unexpected key\(s\) in state_dict: \"bogus\""):
        LoopMaskTransform(ExactMatch("obs")).load_state_dict({**state, "bogus": torch.zeros(1)})


def test_a_pending_bound_of_one_holds_one_transition():
    t = LoopMaskTransform(ExactMatch("observation"), max_pending_transitions=1)
    t(_steps([1], [False], [0]))
    assert t.pending_transitions == 1
    with pytest.raises(RuntimeError, match="max_pending_transitions=1"):
        t(_steps([2], [False], [0]))


def test_loop_rates_of_the_last_batch_and_after_a_reset():
    t = LoopMaskTransform(ExactMatch("observation"))
    assert math.isnan(t.last_loop_rate) and math.isnan(t.loop_rate)
    t(_steps([1, 2, 1, 3], [False, False, False, True], [0] * 4))
    assert t.last_loop_rate == 0.25
    t(_steps([1, 2], [False, False], [1, 1]))  # held back: nothing emitted
    assert math.isnan(t.last_loop_rate) and t.loop_rate == 0.25
    t.reset_state()
    assert math.isnan(t.last_loop_rate) and math.isnan(t.loop_rate) and t.pending_transitions == 0


def test_padding_is_not_counted_in_the_loop_rate_and_a_batch_of_padding_only_is_all_false():
    t = LoopMaskTransform(ExactMatch("observation"))
    padded = _steps([1, 2, 1, 3, 0, 0], [False, False, False, True, False, False], [0, 0, 0, 0, 0, 0])
    padded["collector", "mask"] = torch.tensor([True, True, True, True, False, False])
    phi = t(padded)["loop_mask"].squeeze(-1)
    assert phi.tolist() == [True, False, True, True, False, False]
    assert (t.processed_transitions, t.masked_transitions, t.last_loop_rate) == (4, 1, 0.25)
    padding = padded.exclude("loop_mask")
    padding["collector", "mask"] = torch.zeros(6, dtype=torch.bool)
    out = t(padding)
    assert (
        out.shape == (6,)
        and not out["loop_mask"].any()
        and t.processed_transitions == 4
        and math.isnan(t.last_loop_rate)
    )


def test_trajectory_ids_beyond_float32_precision_and_of_any_integer_dtype():
    t = LoopMaskTransform(ExactMatch("observation"))
    t(_steps([1, 2], [False, True], [2**24 + 1] * 2))  # ended while the env slot of id 2^24 is still open
    assert t(_steps([3, 4], [False, True], [2**24] * 2))["loop_mask"].all()  # 2^24 + 1 and 2^24: two float32 twins
    t = LoopMaskTransform(ExactMatch("observation"))
    first = _steps([1, 2, 3], [False, True, False], [5, 5, 6])
    first["collector", "traj_ids"] = first["collector", "traj_ids"].to(torch.int32)
    t(first.clone())
    second = _steps([2, 3], [False, True], [6, 6])
    second["collector", "traj_ids"] = second["collector", "traj_ids"].to(torch.int32)
    assert t(second)["loop_mask"].squeeze(-1).tolist() == [True, False, True]
    reused = _steps([7], [True], [6])
    reused["collector", "traj_ids"] = reused["collector", "traj_ids"].to(torch.int32)
    with pytest.raises(ValueError, match=r"\[6\] continue after"):
        t(reused)


def test_a_nested_mask_key_passes_through_the_replay_buffer():
    t = LoopMaskTransform(ExactMatch("observation"), out_key=("lp", "phi"))
    rb = ReplayBuffer(storage=LazyTensorStorage(20), transform=t)
    rb.extend(_steps([1, 2, 1, 3], [False, False, False, True], [0] * 4))
    assert rb.sample(4)["lp", "phi"].shape == (4, 1)
    masked = _steps([5, 6], [False, False], [1, 1])  # unfinished, but already masked: stored as it is
    masked["lp", "phi"] = torch.ones(2, 1, dtype=torch.bool)
    rb.extend(masked)
    assert len(rb) == 6 and t.pending_transitions == 0 and t.processed_transitions == 4
    with pytest.raises(
        KeyError,
        match=re.escape("the replay buffer sampled data without ('lp', 'phi'). Masks are attached on extend()"),
    ):
        t(masked.exclude(("lp", "phi")))


def test_chunk_size_reaches_the_pairwise_path_of_trajectories():
    obs = [0.0, 1.0, 0.05, 3.0, 1.02, 7.0]
    batch = _steps(obs, [False] * 5 + [True], [0] * 6)
    batch["observation"] = batch["observation"].unsqueeze(-1)
    metric = ChunkRecorder("observation", 0.1)
    phi = LoopMaskTransform(metric, chunk_size=2)(batch)["loop_mask"].squeeze(-1)
    assert phi.tolist() == brute_force_loop_mask(obs, [False] * 5 + [True], lambda a, b: abs(a - b) <= 0.1)
    assert metric.chunks == [2, 2, 2]


# ------------------------------------------------------------------------------------------------------ metrics


def test_metric_messages_name_the_metric_key_and_shapes():
    td = TensorDict({"obs": torch.zeros(3), ("next", "done"): torch.zeros(3, 1, dtype=torch.bool)}, [3])
    with pytest.raises(KeyError) as missing:
        GridCell("position", 1.0).keys(td)
    assert missing.value.args[0] == (
        "GridCell reads the key 'position', which the tensordict does not hold (it has [\"('next', 'done')\", 'obs'])."
    )
    with pytest.raises(TypeError, match=re.escape("GreedyLoops wraps a KeyedMetric, got EpsilonBall.")):
        GreedyLoops(EpsilonBall("obs", 0.1))
    cell = KeyFunction(lambda row, column: row * 10 + column, in_keys=["row", "column"])
    assert (
        repr(GreedyLoops(cell, explored_key="random"))
        == "GreedyLoops(metric=KeyFunction(in_keys=['row', 'column']), explored_key='random')"
    )


def test_exact_match_keys_of_small_integer_scalars_are_int64():
    keys = ExactMatch("cell").keys(TensorDict({"cell": torch.tensor([3, 300, 3], dtype=torch.int16)}, [3]))
    assert keys.dtype == torch.int64 and keys.tolist() == [3, 300, 3]


def test_grid_cells_of_float32_positions_are_exact():
    """The cell of each stored (float32) position, decided in exact rational arithmetic: float32 arithmetic would
    round e.g. 0.7f / 0.1 up to 7 and put 0.69999999 in cell 7."""
    positions = torch.rand(400, 2, generator=torch.Generator().manual_seed(0)) * 3 - 1
    positions[0] = torch.tensor([0.7, 0.3])
    for metric in (
        GridCell("position", 0.1),
        GridCell("position", [0.1, 0.3], origin=[0.0, -0.2]),
    ):  # one size, one per dim
        cells = metric.cells(TensorDict({"position": positions}, [400]))
        sizes, origin = metric.cell_size.expand(2).tolist(), metric.origin.expand(2).tolist()
        expected = [
            [math.floor((Fraction(x) - Fraction(origin[d])) / Fraction(sizes[d])) for d, x in enumerate(row)]
            for row in positions.tolist()
        ]
        assert cells.tolist() == expected and cells[0, 0] == 6


def test_grid_cell_keys_of_a_batch_of_rows_equal_those_of_the_flat_steps():
    positions = torch.tensor([[[0.5, 0.5], [1.5, 0.5], [0.2, 0.9]], [[1.1, 0.1], [0.1, 0.1], [5.0, 5.0]]])
    keys = GridCell("position", 1.0).keys(TensorDict({"position": positions}, [2, 3]))
    flat = GridCell("position", 1.0).keys(TensorDict({"position": positions.reshape(6, 2)}, [6]))
    assert keys.shape == (2, 3) and torch.equal(keys.reshape(-1), flat) and len(set(flat.tolist())) == 3


def test_grid_cell_revisits_cells_are_grid_cells_of_the_same_origin():
    td = TensorDict(
        {
            "position": torch.tensor([[0.05], [0.25], [0.95], [1.4]]),
            ("next", "done"): torch.zeros(4, 1, dtype=torch.bool),
        },
        [4],
    )
    for origin in (0.0, 0.5):
        expected = GridCell("position", 0.3, origin=origin).cells(td)
        assert torch.equal(GridCellRevisits("position", 0.3, origin=origin).cells(td), expected)
    assert GridCellRevisits("position", 0.3).cells(td).squeeze(-1).tolist() == [0, 0, 3, 4]


def test_greedy_loops_read_the_explored_flag_after_all_of_the_metric_keys():
    """With a metric of two in_keys the explored flag is the third entry read, not the second."""
    cell = KeyFunction(lambda row, column: row * 10 + column, in_keys=["row", "column"])
    td = TensorDict(
        {
            "row": torch.tensor([0, 0, 0, 1, 0]),
            "column": torch.tensor([1, 2, 1, 1, 1]),
            "explored": torch.tensor([False, False, False, True, False]),
        },
        [5],
    )
    done = torch.tensor([False, False, False, False, True])
    # cell 1 at steps 0, 2, 4; the stretch 2 -> 4 took an exploratory action (step 3): only the loop 0 -> 2 counts
    assert loop_mask(GreedyLoops(cell).keys(td), done).tolist() == [True, False, True, True, True]


def _revisit_brute_force(keys, done):
    """The revisit metric's definition: steps i < j are the same state iff their keys agree and the episode left that
    state in between."""
    steps = list(enumerate(keys))
    left = lambda a, b: a[1] == b[1] and any(keys[k] != a[1] for k in range(a[0] + 1, b[0]))  # noqa: E731
    return brute_force_loop_mask(steps, done, left)


@pytest.mark.parametrize("keys", [[5, 6, 1, 7, 1], [9, 1, 9, 2, 3, 4, 5], [4, 4, 5, 4, 6, 6]])
def test_revisit_keys_of_single_runs_never_collide_with_revisited_states(keys):
    done = [False] * (len(keys) - 1) + [True]
    phi = loop_mask(revisit_keys(torch.tensor(keys), torch.tensor(done)), torch.tensor(done))
    assert phi.tolist() == _revisit_brute_force(keys, done)


def test_revisit_keys_and_revisited_steps_of_no_steps():
    keys, done = torch.zeros(2, 0, dtype=torch.int64), torch.zeros(2, 0, dtype=torch.bool)
    assert revisit_keys(keys, done).shape == (2, 0)
    revisits = revisited_steps(keys, done)
    assert revisits.shape == (2, 0) and revisits.dtype == torch.bool


# ---------------------------------------------------------------------------------------- shaping transforms


def test_costs_may_be_zero_but_not_a_bool():
    td = TensorDict({("next", "reward"): torch.tensor([[0.5]])}, [1])
    assert LivingPenalty(cost=0)(td.clone())["next", "reward"].item() == 0.5
    with pytest.raises(ValueError, match=re.escape("LivingPenalty: cost must be a finite number >= 0, got True.")):
        LivingPenalty(cost=True)


def test_living_penalty_forward_on_collected_transitions():
    t = LivingPenalty(cost=0.25, reward_key="r")
    assert t.in_keys == t.out_keys == ["r"]
    out = t(TensorDict({"observation": torch.zeros(2), ("next", "r"): torch.tensor([[1.0], [0.0]])}, [2]))
    assert out["next", "r"].squeeze(-1).tolist() == [0.75, -0.25] and out["observation"].tolist() == [0.0, 0.0]


def test_reward_cost_spec_keeps_the_reward_dtype_and_shape():
    spec = LivingPenalty(cost=0.1).transform_reward_spec(
        Composite(reward=Bounded(0.0, 1.0, shape=(3, 1), dtype=torch.float64))
    )
    assert (
        isinstance(spec["reward"], Unbounded)
        and spec["reward"].dtype == torch.float64
        and spec["reward"].shape == (3, 1)
    )


def test_revisit_penalty_keeps_a_low_precision_reward_dtype_and_refuses_envs_and_pairwise_metrics():
    td = TensorDict(
        {
            "observation": torch.tensor([0, 1, 0, 2]),
            ("next", "reward"): torch.ones(4, 1, dtype=torch.bfloat16),
            ("next", "done"): torch.tensor([[False], [False], [False], [True]]),
        },
        [4],
    )
    reward = RevisitPenalty(ExactMatch("observation"), cost=0.5)(td)["next", "reward"]
    assert reward.dtype == torch.bfloat16 and reward.squeeze(-1).tolist() == [1.0, 0.5, 1.0, 1.0]
    with pytest.raises(TypeError, match=re.escape("RevisitPenalty needs a KeyedMetric (state keys), got EpsilonBall.")):
        RevisitPenalty(EpsilonBall("observation", 0.1), cost=0.1)
    env = TransformedEnv(SlipCliffEnv(), RevisitPenalty(ExactMatch("observation"), cost=0.1))
    with pytest.raises(ValueError, match=re.escape(RevisitPenalty.ENV_ERR)):
        env.rollout(2)


# ------------------------------------------------------------------------------------------- time transforms


def test_remaining_steps_range_error_and_dtype():
    with pytest.raises(
        ValueError, match=re.escape("remaining_steps: step_count must lie in [0, 30], got values from -1 to 5.")
    ):
        remaining_steps(torch.tensor([[-1], [5]]), 30)
    with pytest.raises(ValueError, match=re.escape("got values from 0 to 31.")):
        remaining_steps(torch.tensor([[0], [31]]), 30)
    remaining = remaining_steps(torch.tensor([[0], [29]], dtype=torch.int32), 30)
    assert remaining.dtype == torch.int64 and remaining.squeeze(-1).tolist() == [30, 1]


def test_time_transforms_need_a_positive_integer_limit_and_a_step_counter():
    for bad in (True, 2.5, 0):
        with pytest.raises(
            ValueError, match=re.escape(f"TimeIndexedState: max_steps must be a positive integer, got {bad!r}.")
        ):
            TimeIndexedState(max_steps=bad)
    assert RemainingStepsFeature(max_steps=1, in_keys=["x"]).max_steps == 1
    env = TransformedEnv(GymEnv("FrozenLake-v1"), TimeIndexedState(max_steps=30))  # a real env without a step counter
    with pytest.raises(
        KeyError,
        match=re.escape("TimeIndexedState: the env emits no 'step_count'; add a StepCounter transform to the env"),
    ):
        env.reset()


def test_time_indexed_state_of_uint8_cells_and_its_spec():
    t = TimeIndexedState(max_steps=30)
    td = TensorDict(
        {"observation": torch.tensor([18, 29], dtype=torch.uint8), "step_count": torch.tensor([[0], [30]])}, [2]
    )
    assert t._call(td)["observation_time"].tolist() == [18 * 31 + 30, 29 * 31]  # no uint8 wrap-around
    env = TransformedEnv(SlipCliffEnv(), t)
    assert env.observation_spec["observation_time"].space.n == 30 * 31


def test_remaining_steps_channel_of_uint8_images_on_the_cliff_env():
    channels_first = PermuteTransform((-1, -3, -2), in_keys=["pixels"])  # [H, W, C] -> [C, H, W]
    env = TransformedEnv(
        SlipCliffEnv(batch_size=[2], seed=0, render_mode="rgb_array"),
        Compose(channels_first, RemainingStepsFeature(max_steps=30, in_keys=["pixels"], dim=-3)),
    )
    check_env_specs(env)
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout["pixels"].shape == (2, 5, 4, 80, 96) and env.observation_spec["pixels"].dtype == torch.uint8
    expected = ((30 - rollout["step_count"]).float() / 30 * 255).round().to(torch.uint8)
    assert torch.equal(rollout["pixels"][..., 3, :, :], expected.reshape(2, 5, 1, 1).expand(2, 5, 80, 96))


def test_remaining_steps_feature_keeps_the_observation_dtype_and_spec():
    t = RemainingStepsFeature(max_steps=4, in_keys=["x", "y"])
    td = TensorDict(
        {"x": torch.zeros(2, 3, dtype=torch.float16), "y": torch.zeros(2, 1), "step_count": torch.tensor([[0], [3]])},
        [2],
    )
    out = t._call(td)
    assert out["x"].dtype == torch.float16 and out["x"][:, -1].tolist() == [1.0, 0.25]
    specs = t.transform_observation_spec(
        Composite(
            x=Bounded(0.0, 0.5, shape=(2, 3), dtype=torch.float16), y=Unbounded(shape=(2, 1), dtype=torch.float64)
        )
    )
    assert (
        specs["x"].dtype == torch.float16 and specs["x"].shape == (2, 4) and specs["x"].space.high.max().item() == 1.0
    )
    assert isinstance(specs["y"], Unbounded) and specs["y"].dtype == torch.float64 and specs["y"].shape == (2, 2)
