"""Similarity metrics: exactness of keys, grid cells, epsilon balls, user callables, hydra construction, bad input."""

import pytest
import torch
from hydra.utils import instantiate
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from tensordict import TensorDict

from torchrl_lp.transforms import EmbeddingBall, EpsilonBall, ExactMatch, GridCell, KeyFunction, LoopMaskTransform


def _td(**entries):
    n = next(iter(entries.values())).shape[0]
    return TensorDict(entries, batch_size=[n])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-2, 2), st.integers(-2, 2), st.integers(-2, 2)), min_size=1, max_size=30))
def test_exact_match_keys_equal_iff_tensors_equal(rows):
    obs = torch.tensor(rows, dtype=torch.int16).reshape(-1, 3, 1)  # any dtype and shape
    keys = ExactMatch("obs").keys(_td(obs=obs))
    for i in range(len(rows)):
        for j in range(len(rows)):
            assert bool(keys[i] == keys[j]) == torch.equal(obs[i], obs[j])


def test_exact_match_floats_images_and_signed_zero():
    obs = torch.tensor([[0.0, 1.5], [-0.0, 1.5], [0.0, 1.5000001], [1e-30, 1.5]])
    keys = ExactMatch("obs").keys(_td(obs=obs))
    assert keys[0] == keys[1] and len({*keys.tolist()}) == 3
    pixels = torch.randint(0, 255, (6, 3, 8, 8), dtype=torch.uint8)
    pixels[4] = pixels[1]
    keys = ExactMatch("pixels").keys(_td(pixels=pixels))
    assert keys[4] == keys[1] and len({*keys.tolist()}) == 5
    with pytest.raises(ValueError, match="'obs' holds NaN"):
        ExactMatch("obs").keys(_td(obs=torch.tensor([[float("nan")]])))


def test_exact_match_integer_scalars_are_their_own_key():
    keys = ExactMatch("observation").keys(_td(observation=torch.tensor([5, 3, 5])))
    assert keys.tolist() == [5, 3, 5]


def test_grid_cell_matches_floor_division_and_per_dim_sizes():
    position = torch.tensor([[0.1, 0.1], [0.9, 1.9], [1.1, 0.1], [-0.1, 0.1], [0.2, 0.3]])
    metric = GridCell("position", cell_size=[1.0, 2.0])
    cells = metric.cells(_td(position=position))
    assert cells.tolist() == [[0, 0], [0, 0], [1, 0], [-1, 0], [0, 0]]
    keys = metric.keys(_td(position=position))
    assert keys[0] == keys[1] == keys[4] and len({*keys.tolist()}) == 3


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), [1.0, 0.0]])
def test_grid_cell_rejects_bad_cell_size(bad):
    with pytest.raises(ValueError, match="cell_size must be finite and > 0"):
        GridCell("position", cell_size=bad)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_grid_cell_rejects_nonfinite_positions(value):
    with pytest.raises(ValueError, match=r"'position' holds NaN or inf positions \(first at flat index 3\)"):
        GridCell("position", cell_size=1.0).keys(_td(position=torch.tensor([[0.0, 0.0], [0.0, value]])))


@pytest.mark.parametrize("eps", [0.0, -0.5, float("nan")])
def test_epsilon_ball_rejects_bad_eps(eps):
    with pytest.raises(ValueError, match="eps must be finite and > 0"):
        EpsilonBall("position", eps=eps)


def test_epsilon_ball_is_a_distance_threshold():
    metric = EpsilonBall("position", eps=1.0, p=1)
    a = torch.tensor([[[0.0, 0.0]]])
    b = torch.tensor([[[0.5, 0.5], [0.6, 0.5]]])
    assert metric.similar(a, b).tolist() == [[[True, False]]]


def test_missing_key_names_the_key():
    with pytest.raises(KeyError, match="reads the key .*position"):
        GridCell("position", cell_size=1.0).keys(_td(observation=torch.zeros(3)))


def test_key_function_and_embedding_ball_drive_the_transform():
    # A user metric: the column of a 4-wide grid. Steps 0 (col 0), 1 (col 1), 2 (col 0 again): step 1 is in a loop.
    td = TensorDict(
        {
            "observation": torch.tensor([0, 5, 8, 3]),
            ("next", "done"): torch.tensor([[False], [False], [False], [True]]),
        },
        batch_size=[4],
    )
    column = KeyFunction(lambda obs: obs % 4, in_keys=["observation"])
    assert LoopMaskTransform(column)(td.clone())["loop_mask"].squeeze(-1).tolist() == [True, False, True, True]
    embedding = torch.nn.Embedding(9, 2)
    with torch.no_grad():
        embedding.weight.copy_(torch.tensor([[float(i % 4), 0.0] for i in range(9)]))
    ball = EmbeddingBall(embedding, in_keys=["observation"], eps=0.1)
    assert LoopMaskTransform(ball)(td.clone())["loop_mask"].squeeze(-1).tolist() == [True, False, True, True]
    with pytest.raises(ValueError, match="integer keys of shape"):
        KeyFunction(lambda obs: obs.float(), in_keys=["observation"]).keys(td)


def test_metrics_from_hydra_config():
    config = OmegaConf.create(
        {
            "grid": {"_target_": "torchrl_lp.transforms.GridCell", "key": "position", "cell_size": 32.0},
            "ball": {"_target_": "torchrl_lp.transforms.EpsilonBall", "key": ["next", "position"], "eps": 0.5},
            "transform": {
                "_target_": "torchrl_lp.transforms.LoopMaskTransform",
                "metric": {"_target_": "torchrl_lp.transforms.ExactMatch", "key": "observation"},
                "strict": True,
            },
        }
    )
    grid, ball, transform = instantiate(config.grid), instantiate(config.ball), instantiate(config.transform)
    assert isinstance(grid, GridCell) and float(grid.cell_size) == 32.0
    assert ball.in_keys == [("next", "position")] and type(ball.in_keys[0]) is tuple
    assert isinstance(transform.metric, ExactMatch) and transform.strict
