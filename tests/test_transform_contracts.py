"""Exact messages, dtypes, defaults and edge cases of the transforms (metrics, BinarySuccessReward, the loop-mask
transform) that mutation testing (``make mutate``) showed no test pinned."""

import re

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite

from conftest import brute_force_loop_mask
from torchrl_lp.transforms import (
    BinarySuccessReward,
    EmbeddingBall,
    EpsilonBall,
    ExactMatch,
    GridCell,
    KeyFunction,
    LoopMaskTransform,
    metric_loop_mask,
)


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
    empty = metric_loop_mask(ExactMatch("observation"), TensorDict({"observation": torch.zeros(0)}, [0]), torch.zeros(0, dtype=torch.bool))
    assert empty.shape == (0,) and empty.dtype == torch.bool


@pytest.mark.parametrize("chunk_size", [1, 3])
def test_chunk_size_reaches_the_pairwise_path(chunk_size, monkeypatch):
    import torchrl_lp.transforms.loop_mask as module

    seen = []
    real = module.loop_mask_pairwise
    monkeypatch.setattr(module, "loop_mask_pairwise", lambda *a, chunk_size: seen.append(chunk_size) or real(*a, chunk_size=chunk_size))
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
    message = re.escape("rows [0, 1, 2, 3, 4, 5, 6, 7, 8, 9] end with an unfinished episode (('next', 'done') is False") + \
        r".*no trajectory ids \('collector', 'traj_ids'\)"
    with pytest.raises(ValueError, match=message):
        LoopMaskTransform(ExactMatch("observation"))(rows)


# ------------------------------------------------------------------------------------------------ functional core


def test_pairwise_errors_name_the_shapes_and_values():
    from torchrl_lp.transforms.functional import loop_mask_pairwise

    done = torch.tensor([False, True])
    same = lambda a, b: torch.cdist(a, b) <= 0.1  # noqa: E731
    with pytest.raises(ValueError, match=re.escape("states' leading dims must have the shape of done (2,), got (3, 1).")):
        loop_mask_pairwise(torch.zeros(3, 1), done, same)
    with pytest.raises(ValueError, match=re.escape("chunk_size must be a positive integer, got 0.")):
        loop_mask_pairwise(torch.zeros(2, 1), done, same, chunk_size=0)
    with pytest.raises(ValueError, match=re.escape("must return a bool tensor of shape (1, 2, 1), got (1, 2, 1) with dtype torch.float32")):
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
    assert restored.pending_transitions == 0 and restored.processed_transitions == 3 and restored.masked_transitions == 1
    with pytest.raises(RuntimeError, match=r"Missing key\(s\) in state_dict: .*ended_ids"):
        LoopMaskTransform(ExactMatch("obs")).load_state_dict({})
