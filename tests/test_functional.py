"""loop_mask and loop_mask_pairwise against the brute-force transcription of Algorithm 1."""

import re

import pytest
import torch
from conftest import brute_force_loop_mask
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_lp.transforms.functional import episode_ids, loop_mask, loop_mask_pairwise


@st.composite
def rows_of_episodes(draw, max_rows=4, max_len=14):
    """Random [B, T] keys and done flags; small key alphabets make loop-heavy rows, large ones loop-free rows."""
    rows = draw(st.integers(1, max_rows))
    length = draw(st.integers(1, max_len))
    alphabet = draw(st.sampled_from([2, 3, 5, 1000]))
    keys = draw(
        st.lists(st.lists(st.integers(0, alphabet - 1), min_size=length, max_size=length), min_size=rows, max_size=rows)
    )
    done = draw(st.lists(st.lists(st.booleans(), min_size=length, max_size=length), min_size=rows, max_size=rows))
    return torch.tensor(keys), torch.tensor(done)


def _brute_rows(keys, done, same=lambda a, b: a == b):
    return torch.tensor([brute_force_loop_mask(k, d, same) for k, d in zip(keys.tolist(), done.tolist())])


@settings(max_examples=300, deadline=None)
@given(rows_of_episodes())
def test_loop_mask_equals_algorithm_1(data):
    keys, done = data
    assert torch.equal(loop_mask(keys, done), _brute_rows(keys, done))


@settings(max_examples=150, deadline=None)
@given(rows_of_episodes(), st.integers(1, 5))
def test_pairwise_exact_predicate_equals_algorithm_1(data, chunk_size):
    keys, done = data
    states = keys.float().unsqueeze(-1)
    phi = loop_mask_pairwise(states, done, lambda a, b: torch.cdist(a, b) < 0.5, chunk_size=chunk_size)
    assert torch.equal(phi, _brute_rows(keys, done))


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=1, max_size=12),
    st.lists(st.booleans(), min_size=12, max_size=12),
    st.integers(1, 4),
)
def test_pairwise_epsilon_ball_equals_algorithm_1(positions, done, chunk_size):
    """A non-transitive predicate (|a - b| <= 0.5): the brute force compares every pair too."""
    done = done[: len(positions)]
    states = torch.tensor(positions, dtype=torch.float64).reshape(1, -1, 1)
    phi = loop_mask_pairwise(states, torch.tensor([done]), lambda a, b: torch.cdist(a, b) <= 0.5, chunk_size=chunk_size)
    expected = brute_force_loop_mask(positions, done, lambda a, b: abs(a - b) <= 0.5)
    assert phi[0].tolist() == expected


@pytest.mark.parametrize("chunk_size", [1, 37, 256, 1000])
def test_pairwise_equals_keyed_on_long_rows(chunk_size):
    """Long rows (several chunks, several episodes): the pairwise path with an exact predicate equals loop_mask."""
    generator = torch.Generator().manual_seed(chunk_size)
    keys = torch.randint(0, 40, (3, 700), generator=generator)
    done = torch.rand(3, 700, generator=generator) < 0.01
    phi = loop_mask_pairwise(
        keys.unsqueeze(-1).float(), done, lambda a, b: torch.cdist(a, b) < 0.5, chunk_size=chunk_size
    )
    assert torch.equal(phi, loop_mask(keys, done))


def test_loop_free_and_loop_heavy_rows():
    done = torch.zeros(1000, dtype=torch.bool)
    assert loop_mask(torch.arange(1000), done).all()  # loop-free: every step keeps its target
    back_and_forth = torch.arange(1000) % 2  # 0 1 0 1 ...: everything but the two ends is inside a loop
    phi = loop_mask(back_and_forth, done)
    assert phi[0] and phi[-1] and not phi[1:-1].any()


def test_single_step_and_empty():
    assert loop_mask(torch.tensor([[7]]), torch.tensor([[True]])).tolist() == [[True]]
    assert loop_mask(torch.zeros(0, 0, dtype=torch.int64), torch.zeros(0, 0, dtype=torch.bool)).shape == (0, 0)
    empty = loop_mask_pairwise(torch.zeros(0, 3), torch.zeros(0, dtype=torch.bool), lambda a, b: torch.cdist(a, b) < 1)
    assert empty.shape == (0,)


def test_leading_batch_dims_are_independent_rows():
    keys = torch.tensor([[[1, 2, 1], [3, 3, 3]], [[1, 1, 5], [4, 2, 4]]])
    done = torch.zeros_like(keys, dtype=torch.bool)
    phi = loop_mask(keys, done)
    assert phi.shape == keys.shape
    assert phi.tolist() == [[[True, False, True], [True, False, True]], [[True, True, True], [True, False, True]]]


def test_episode_ids_restart_each_row():
    done = torch.tensor([[True, False], [False, False]])
    assert episode_ids(done).tolist() == [[0, 1], [2, 2]]


def test_bad_input():
    done = torch.zeros(4, dtype=torch.bool)
    with pytest.raises(TypeError, match="integer"):
        loop_mask(torch.zeros(4), done)
    with pytest.raises(ValueError, match=r"shape of done \(4,\)"):
        loop_mask(torch.zeros(5, dtype=torch.int64), done)
    with pytest.raises(TypeError, match="done must be a bool"):
        loop_mask(torch.zeros(4, dtype=torch.int64), torch.zeros(4))
    with pytest.raises(ValueError, match="chunk_size"):
        loop_mask_pairwise(torch.zeros(4, 2), done, lambda a, b: torch.cdist(a, b) < 1, chunk_size=0)
    with pytest.raises(ValueError, match="similar"):
        loop_mask_pairwise(torch.zeros(4, 2), done, lambda a, b: torch.cdist(a, b))


def test_errors_name_the_offending_dtype_shape_and_tensor():
    done = torch.zeros(4, dtype=torch.bool)
    with pytest.raises(TypeError, match=re.escape("done must be a bool tensor, got dtype torch.int64.")):
        episode_ids(torch.zeros(4, dtype=torch.int64))
    with pytest.raises(ValueError, match=re.escape("done needs at least one (time) dimension, got a 0-d tensor.")):
        episode_ids(torch.tensor(True))
    with pytest.raises(ValueError, match=re.escape("state_keys must have the shape of done (4,), got (2, 2).")):
        loop_mask(torch.zeros(2, 2, dtype=torch.int64), done)
    for dtype in (torch.float32, torch.bool, torch.complex64):  # not integer keys, whatever the dtype's kind
        with pytest.raises(
            TypeError,
            match=re.escape(
                f"state_keys must be an integer tensor (int64 keys from a keyed metric), got dtype {dtype}."
            ),
        ):
            loop_mask(torch.zeros(4, dtype=dtype), done)


def test_episode_ids_of_rows_without_steps():
    ids = episode_ids(torch.zeros(2, 0, dtype=torch.bool))
    assert ids.shape == (2, 0) and ids.dtype == torch.int64


def test_keys_of_any_int64_range_are_never_confused():
    """Keys are compacted to int32 for speed only where the range allows: keys 2^32 apart stay distinct states."""
    done = torch.tensor([False, False, True])
    for keys in ([0, 1, 2**32], [-(2**32), 1, 0], [2**62, -(2**62), 2**62 + 2**32]):
        assert loop_mask(torch.tensor(keys), done).all(), keys
    assert loop_mask(torch.tensor([-(2**62), 5, -(2**62)]), done).tolist() == [True, False, True]


def test_outputs_stay_on_the_inputs_device_whatever_the_default_device():
    """Every tensor the functional core creates follows its inputs' device, not torch's default device (users of
    ``torch.set_default_device("cuda")`` with CPU data). The meta device stands in for a second device on a CPU-only
    machine."""
    keys, done = torch.tensor([[1, 2, 1, 3]]), torch.tensor([[False, False, False, True]])
    states = keys.unsqueeze(-1).float()
    with torch.device("meta"):
        outputs = [
            loop_mask(keys, done),
            loop_mask_pairwise(states, done, lambda a, b: torch.cdist(a, b) < 0.5, chunk_size=2),
            episode_ids(torch.zeros(2, 0, dtype=torch.bool, device="cpu")),
        ]
    assert [out.device.type for out in outputs] == ["cpu"] * 3
    assert outputs[0].tolist() == outputs[1].tolist() == [[True, False, True, True]]


def test_pairwise_compares_each_step_in_exactly_one_chunk():
    """The memory bound: ``similar`` gets at most ``chunk_size`` steps i per call, each step in exactly one call,
    compared with the steps after the chunk's first (11 steps, chunks of 4: steps 0-3, 4-7, 8-10)."""
    calls = []

    def similar(a, b):
        calls.append((a.shape[1], b.shape[1]))
        return torch.cdist(a, b) < 0.5

    keys = torch.randint(0, 4, (2, 11), generator=torch.Generator().manual_seed(0))
    done = torch.zeros(2, 11, dtype=torch.bool)
    phi = loop_mask_pairwise(keys.unsqueeze(-1).float(), done, similar, chunk_size=4)
    assert calls == [(4, 10), (4, 6), (3, 2)]
    assert torch.equal(phi, loop_mask(keys, done))
