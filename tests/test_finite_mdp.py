"""The finite-MDP model: its constructors reproduce the models they read, and bad tables get clear errors."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from torchrl_lp.analysis import FiniteMDP
from torchrl_lp.envs.cliff_layout import DEFAULT_LAYOUT, parse_layout, transition_probabilities

WALLED_LAYOUT = "S.#.G\n.~~~.\nCC.CC"


def dense(mdp: FiniteMDP) -> torch.Tensor:
    """``P[s, a, s']`` of the sparse table."""
    out = torch.zeros(mdp.n_states, mdp.n_actions, mdp.n_states, dtype=torch.float64)
    return out.scatter_add_(2, mdp.next_states, mdp.probs)


def two_state_fields(**changes):
    """A valid 3-state model's fields (0 -a0-> goal 2 w.p. 0.5 else stays; a1 -> failure 1), with ``changes``."""
    fields = dict(
        next_states=torch.tensor([[[2, 0], [1, 0]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]]),
        probs=torch.tensor([[[0.5, 0.5], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [1.0, 0.0]]], dtype=torch.float64),
        goal=torch.tensor([False, False, True]),
        failure=torch.tensor([False, True, False]),
        start=torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        max_steps=4,
        action_mask=torch.ones(3, 2, dtype=torch.bool),
    )
    fields.update(changes)
    return fields


@pytest.mark.parametrize("layout", [DEFAULT_LAYOUT, WALLED_LAYOUT, "S~G", "S~~G\nCCCC"])
@pytest.mark.parametrize("p_slip", [0.0, 0.1, 0.35, 1.0])
def test_from_cliff_is_the_cliff_model(layout, p_slip):
    grid = parse_layout(layout)
    mdp = FiniteMDP.from_cliff(layout, p_slip=p_slip, max_steps=7)
    torch.testing.assert_close(dense(mdp), transition_probabilities(grid, p_slip=p_slip), rtol=0, atol=0)
    assert torch.equal(mdp.goal, grid.goal_mask) and torch.equal(mdp.failure, grid.cliff_mask)
    assert mdp.start[grid.start_cell] == 1.0 and mdp.start.sum() == 1.0 and mdp.max_steps == 7
    assert mdp.action_mask.all() and mdp.next_states.shape == (grid.n_cells, 4, 2)


def test_reachable_states_of_the_walled_cliff():
    reached = FiniteMDP.from_cliff(WALLED_LAYOUT, p_slip=0.1, max_steps=7).reachable()
    grid = parse_layout(WALLED_LAYOUT)
    assert not reached[grid.wall_mask].any() and reached[~grid.wall_mask].all()
    # Cliff cells are entered by moving down; the one under G is not (terminal states are entered, never left).
    assert FiniteMDP.from_cliff("S.G\nCCC", p_slip=0.0, max_steps=3).reachable().tolist() == [True] * 5 + [False]


def test_from_table_dense_and_mapping_agree():
    table = {0: {0: [(0.5, 2, 1.0, True), (0.5, 0, 0.0, False)], 1: [(1.0, 1)]}, 1: {0: [(1.0, 1)], 1: [(1.0, 1)]},
             2: {0: [(1.0, 2)], 1: [(1.0, 2)]}}
    from_mapping = FiniteMDP.from_table(table, goal=[2], failure=[1], start=0, max_steps=4)
    from_dense = FiniteMDP.from_table(dense(from_mapping), goal=torch.tensor([False, False, True]), failure=[1],
                                      start=torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), max_steps=4)
    for mdp in (from_mapping, from_dense):
        torch.testing.assert_close(dense(mdp), dense(FiniteMDP(**two_state_fields())), rtol=0, atol=0)
        own = torch.arange(3).view(-1, 1, 1).expand_as(mdp.next_states)
        assert torch.equal(mdp.next_states[mdp.probs == 0], own[mdp.probs == 0])


@pytest.mark.parametrize(
    ("changes", "error", "message"),
    [
        ({"probs": torch.tensor([[[0.5, 0.4], [1.0, 0.0]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2], dtype=torch.float64)},
         ValueError, r"probs must sum to 1 over the outcomes .*\(state 0, action 0\) sums to 0.9"),
        ({"probs": torch.tensor([[[1.5, -0.5], [1.0, 0.0]], [[1.0, 0.0]] * 2, [[1.0, 0.0]] * 2], dtype=torch.float64)},
         ValueError, r"probs must be >= 0, got -0.5 at \(state, action, outcome\) \(0, 0, 1\)"),
        ({"next_states": torch.tensor([[[2, 3], [1, 0]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]])},
         ValueError, r"next_states must be state indices in \[0, 3\), got 3"),
        ({"next_states": torch.tensor([[[2, 0], [1, 2]], [[1, 1], [1, 1]], [[2, 2], [2, 2]]])},
         ValueError, r"probability 0 must point to its own state .*\(0, 1, 1\) points to state 2"),
        ({"action_mask": torch.tensor([[False, False], [True, True], [True, True]])},
         ValueError, r"allows no action in non-terminal states \[0\]"),
        ({"max_steps": 0}, ValueError, "max_steps must be an integer >= 1, got 0"),
        ({"max_steps": 2.5}, ValueError, "max_steps must be an integer >= 1, got 2.5"),
        ({"goal": torch.tensor([False, True, True])}, ValueError, r"states \[1\] are both goal and failure"),
        ({"start": torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64)}, ValueError, "start must be >= 0 and sum to 1"),
        ({"start": torch.tensor([0.5, 0.5, 0.0], dtype=torch.float64)}, ValueError, r"terminal .* states \[1\]"),
        ({"probs": torch.ones(3, 2, 2)}, TypeError, "probs must be a torch.float64 tensor, got torch.float32"),
        ({"goal": [False, False, True]}, TypeError, "goal must be a torch.bool tensor, got list"),
        ({"start": torch.ones(4, dtype=torch.float64) / 4}, ValueError, r"start must have shape \[3\], got \[4\]"),
        ({"action_mask": torch.ones(3, 3, dtype=torch.bool)}, ValueError, r"action_mask must have shape \[3, 2\]"),
        ({"next_states": torch.zeros(3, 2, dtype=torch.long)}, ValueError, r"\[n_states, n_actions, n_outcomes\].*\[3, 2\]"),
    ],
)
def test_bad_model_raises(changes, error, message):
    with pytest.raises(error, match=message):
        FiniteMDP(**two_state_fields(**changes))


def test_model_is_frozen():
    mdp = FiniteMDP(**two_state_fields())
    with pytest.raises(dataclasses.FrozenInstanceError):
        mdp.max_steps = 3


def test_from_table_rejects_unreachable_goal_and_bad_tables():
    cut_off = {0: {0: [(1.0, 0)]}, 1: {0: [(1.0, 2)]}, 2: {0: [(1.0, 2)]}}
    with pytest.raises(ValueError, match=r"no goal state can be reached from the start distribution \(goal states: \[2\]\)"):
        FiniteMDP.from_table(cut_off, goal=[2], start=0, max_steps=5)
    with pytest.raises(ValueError, match="the model has no goal state"):
        FiniteMDP.from_table(cut_off, goal=[], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"transitions\[1\]\[0\] must be a non-empty list"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: []}}, goal=[1], start=0, max_steps=5)
    with pytest.raises(ValueError, match="state 1 has actions"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)], 1: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[1], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"goal must be a bool \[2\] mask or a sequence of state indices in \[0, 2\)"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[5], start=0, max_steps=5)
    with pytest.raises(ValueError, match=r"start must be a state index in \[0, 2\)"):
        FiniteMDP.from_table({0: {0: [(1.0, 1)]}, 1: {0: [(1.0, 1)]}}, goal=[1], start=2, max_steps=5)
    with pytest.raises(ValueError, match="transitions must be a float"):
        FiniteMDP.from_table(torch.zeros(2, 1, 3), goal=[1], start=0, max_steps=5)
