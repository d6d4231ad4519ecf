"""The slip cliff-walk layout module and the native batched TorchRL env."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs, step_mdp
from torchrl.modules import QValueActor

from torchrl_lp.envs import DEFAULT_LAYOUT, SlipCliffEnv
from torchrl_lp.mdp.cliff_layout import DOWN, LEFT, RIGHT, UP, parse_layout, transition_probabilities

WALLED_LAYOUT = """
    S.#.G
    .~~~.
    CC.CC
"""

# --- an independent reference of the dynamics, straight from the ASCII rules --------------------------------------


def reference_transitions(rows: list[str], p_slip: float) -> dict[tuple[int, int], dict[int, float]]:
    """{(cell, action): {next_cell: probability}} for every non-terminal, non-wall cell, from the written rules."""
    n_rows, n_cols = len(rows), len(rows[0])
    deltas = {UP: (-1, 0), RIGHT: (0, 1), DOWN: (1, 0), LEFT: (0, -1)}

    def move(r: int, c: int, action: int) -> int:
        nr, nc = r + deltas[action][0], c + deltas[action][1]
        if not (0 <= nr < n_rows and 0 <= nc < n_cols) or rows[nr][nc] == "#":
            nr, nc = r, c
        return nr * n_cols + nc

    table = {}
    for r in range(n_rows):
        for c in range(n_cols):
            if rows[r][c] in "GC#":
                continue
            for action in range(4):
                outcome: dict[int, float] = {}
                slip = p_slip if rows[r][c] == "~" else 0.0
                for target, prob in ((move(r, c, action), 1.0 - slip), (move(r, c, DOWN), slip)):
                    if prob > 0:
                        outcome[target] = outcome.get(target, 0.0) + prob
                table[(r * n_cols + c, action)] = outcome
    return table


def chi_square_critical(df: int, z: float = 4.75) -> float:
    """Upper quantile of chi-square(df) by the Wilson-Hilferty approximation; z = 4.75 is a 1e-6 tail."""
    h = 2.0 / (9.0 * df)
    return df * (1.0 - h + z * math.sqrt(h)) ** 3


def transition_chi_square(counts: torch.Tensor, probs: torch.Tensor) -> tuple[float, int, int]:
    """Pearson statistic of observed ``counts[s, a, s']`` against ``probs[s, a, s']``, its degrees of freedom, and the
    number of observed transitions the model gives probability 0."""
    visits = counts.sum(-1, keepdim=True)
    expected = visits * probs
    support = probs > 0
    stat = ((counts - expected) ** 2 / expected.clamp_min(1e-300))[support & (visits > 0)].sum().item()
    df = int((support.sum(-1) - 1)[visits.squeeze(-1) > 0].sum().item())
    impossible = int(counts[~support].sum().item())
    return stat, df, impossible


def random_walk_counts(env: SlipCliffEnv, steps: int, seed: int) -> torch.Tensor:
    """``counts[s, a, s']`` of the transitions of a uniform random policy (auto-reset rollout)."""
    torch.manual_seed(seed)
    td = env.rollout(steps, break_when_any_done=False)
    n = env.layout.n_cells
    flat = (td["observation"] * 4 + td["action"]) * n + td["next", "observation"]
    return torch.bincount(flat.flatten(), minlength=n * 4 * n).reshape(n, 4, n).double()


# --- layout parsing and the transition model --------------------------------------------------------------------


@pytest.mark.parametrize("layout", [DEFAULT_LAYOUT, WALLED_LAYOUT, "S~~G\nCCCC"])
@pytest.mark.parametrize("p_slip", [0.0, 0.1, 1.0])
def test_transition_model_matches_reference(layout, p_slip):
    grid = parse_layout(layout)
    probs = transition_probabilities(grid, p_slip=p_slip)
    reference = reference_transitions(list(grid.rows), p_slip)
    for (cell, action), outcome in reference.items():
        expected = torch.zeros(grid.n_cells, dtype=torch.float64)
        for target, prob in outcome.items():
            expected[target] = prob
        torch.testing.assert_close(probs[cell, action], expected, rtol=0, atol=1e-12)
    absorbing = (grid.terminal_mask | grid.wall_mask).nonzero().flatten()
    for cell in absorbing.tolist():
        assert (probs[cell, :, cell] == 1.0).all()
    torch.testing.assert_close(probs.sum(-1), torch.ones(grid.n_cells, 4, dtype=torch.float64))


def test_parse_layout_fields():
    grid = parse_layout(WALLED_LAYOUT)
    assert grid.rows == ("S.#.G", ".~~~.", "CC.CC")
    assert (grid.n_rows, grid.n_cols, grid.n_cells, grid.start_cell) == (3, 5, 15, 0)
    assert grid.goal_mask.nonzero().flatten().tolist() == [4]
    assert grid.wall_mask.nonzero().flatten().tolist() == [2]
    assert grid.slip_mask.nonzero().flatten().tolist() == [6, 7, 8]
    assert grid.cliff_mask.nonzero().flatten().tolist() == [10, 11, 13, 14]
    assert grid.positions[grid.cell_index(2, 3)].tolist() == [2, 3]
    assert parse_layout(grid) is grid
    assert parse_layout(["S.G"]).n_cells == 3


@pytest.mark.parametrize(
    ("layout", "message"),
    [
        ("....\n...G", "exactly one start 'S', found 0"),
        ("S..S\n...G", "exactly one start 'S', found 2"),
        ("S...\nCCCC", "at least one goal 'G'"),
        ("S...\n..G", "row 0 has 4 characters, row 1 has 3"),
        ("S.x.\n...G", "unknown character 'x' at (row 0, col 2)"),
        ("", "no rows"),
    ],
)
def test_bad_layout_raises(layout, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_layout(layout)
    with pytest.raises(ValueError, match="layout"):
        SlipCliffEnv(layout)


def test_bad_layout_type_raises():
    with pytest.raises(TypeError, match="got int"):
        parse_layout(42)


@pytest.mark.parametrize("p_slip", [-0.1, 1.5, "0.1", True, float("nan")])
def test_bad_p_slip_raises(p_slip):
    with pytest.raises(ValueError, match="p_slip must be a number in"):
        SlipCliffEnv(p_slip=p_slip)


@pytest.mark.parametrize("max_steps", [0, -3, 2.5, True])
def test_bad_max_steps_raises(max_steps):
    with pytest.raises(ValueError, match="max_steps must be an integer >= 1"):
        SlipCliffEnv(max_steps=max_steps)


# --- the env ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("batch_size", [(), (5,), (2, 3)])
def test_check_env_specs(batch_size):
    env = SlipCliffEnv(WALLED_LAYOUT, batch_size=batch_size, seed=0)
    check_env_specs(env)
    assert env.action_spec.shape == torch.Size(batch_size)
    assert env.full_observation_spec["observation_onehot"].shape == torch.Size((*batch_size, 15))


@pytest.mark.parametrize("action", [4, -1])
def test_action_out_of_range_raises(action):
    env = SlipCliffEnv(batch_size=[3], seed=0)
    td = env.reset()
    td["action"] = torch.tensor([0, action, 1])
    with pytest.raises(ValueError, match=rf"must be in \{{0, 1, 2, 3\}}.*got \[{action}\]"):
        env.step(td)


def test_float_action_raises():
    env = SlipCliffEnv(batch_size=[2], seed=0)
    td = env.reset().set("action", torch.zeros(2))
    with pytest.raises(ValueError, match="integer categorical 'action' of shape \\(2,\\)"):
        env.step(td)


def test_short_path_without_slip_succeeds_on_the_fifth_step():
    env = SlipCliffEnv(p_slip=0.0, batch_size=[2], seed=0)
    td = env.reset()
    assert td["observation"].tolist() == [18, 18]
    assert not td["success"].any() and not td["done"].any()
    for t in range(1, 6):
        td = env.step(td.set("action", torch.full((2,), RIGHT)))
        nxt = td["next"]
        assert nxt["position"].tolist() == [[3, t], [3, t]]
        assert nxt["step_count"].tolist() == [[t], [t]]
        assert nxt["risk_area"].all().item() == (t < 5)
        assert nxt["success"].tolist() == [[t == 5]] * 2
        assert nxt["reward"].tolist() == [[float(t == 5)]] * 2
        assert nxt["terminated"].all().item() == (t == 5) and nxt["done"].all().item() == (t == 5)
        assert not nxt["truncated"].any()
        torch.testing.assert_close(
            nxt["observation_onehot"], torch.nn.functional.one_hot(nxt["observation"], 30).float()
        )
        td = step_mdp(td)


def test_cliff_terminates_without_reward_and_walls_block():
    env = SlipCliffEnv(WALLED_LAYOUT, p_slip=0.0, batch_size=[3], seed=0)
    td = env.reset()
    # env 0 walks right into the wall at (0, 2); env 1 goes down then down into the cliff; env 2 goes left off-grid.
    td = step_mdp(env.step(td.set("action", torch.tensor([RIGHT, DOWN, LEFT]))))
    assert td["position"].tolist() == [[0, 1], [1, 0], [0, 0]]
    td = env.step(td.set("action", torch.tensor([RIGHT, DOWN, UP])))
    assert td["next", "position"].tolist() == [[0, 1], [2, 0], [0, 0]]
    assert td["next", "terminated"].flatten().tolist() == [False, True, False]
    assert td["next", "reward"].sum() == 0 and not td["next", "success"].any()


def test_truncation_after_max_steps_is_a_failure():
    env = SlipCliffEnv(max_steps=3, batch_size=[4], seed=0)
    td = env.rollout(3, policy=lambda td: td.set("action", torch.full((4,), LEFT)), break_when_any_done=False)
    assert td["next", "truncated"][:, :, 0].tolist() == [[False, False, True]] * 4
    assert td["next", "done"][:, :, 0].tolist() == [[False, False, True]] * 4
    assert not td["next", "terminated"].any() and td["next", "reward"].sum() == 0


def test_partial_reset_only_resets_flagged_envs():
    env = SlipCliffEnv(p_slip=0.0, batch_size=[4], seed=0)
    td = env.reset()
    for _ in range(2):
        td = step_mdp(env.step(td.set("action", torch.full((4,), UP))))
    assert td["position"].tolist() == [[1, 0]] * 4 and td["step_count"].flatten().tolist() == [2] * 4
    flags = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td.set("_reset", flags))
    assert out["position"].tolist() == [[3, 0], [1, 0], [3, 0], [1, 0]]
    assert out["step_count"].flatten().tolist() == [0, 2, 0, 2]
    # The env's own state follows: the next step moves from the reset cells.
    out = env.step(out.set("action", torch.full((4,), RIGHT)))
    assert out["next", "position"].tolist() == [[3, 1], [1, 1], [3, 1], [1, 1]]
    assert out["next", "step_count"].flatten().tolist() == [1, 3, 1, 3]


def test_seeding_is_deterministic():
    def rollout(seed: int) -> TensorDict:
        env = SlipCliffEnv(p_slip=0.5, batch_size=[64], seed=seed)
        torch.manual_seed(1)  # the random policy's actions
        return env.rollout(40, break_when_any_done=False)

    first, again, other = rollout(3), rollout(3), rollout(4)
    assert torch.equal(first["next", "observation"], again["next", "observation"])
    assert not torch.equal(first["next", "observation"], other["next", "observation"])
    env = SlipCliffEnv(p_slip=0.5, batch_size=[64], seed=99)
    env.set_seed(3)
    torch.manual_seed(1)
    assert torch.equal(env.rollout(40, break_when_any_done=False)["next", "observation"], first["next", "observation"])


def test_random_walk_matches_transition_model():
    """Pearson chi-square of 4096 x 60 random-walk transitions against the exact model, at a 1e-6 false-alarm level;
    the same counts must be rejected against a model with the wrong slip probability (the test has power)."""
    env = SlipCliffEnv(p_slip=0.3, batch_size=[4096], seed=0)
    counts = random_walk_counts(env, 60, seed=0)
    stat, df, impossible = transition_chi_square(counts, transition_probabilities(env.layout, p_slip=0.3))
    assert impossible == 0
    assert stat < chi_square_critical(df), (stat, df)
    wrong_stat, _, _ = transition_chi_square(counts, transition_probabilities(env.layout, p_slip=0.25))
    assert wrong_stat > chi_square_critical(df), (wrong_stat, df)


def test_qvalue_actor_drives_the_env():
    """A tabular QValueActor (categorical action space, as the recipes build it) produces actions the env accepts."""
    env = SlipCliffEnv(batch_size=[8], seed=0)
    q_table = torch.zeros(30, 4)
    q_table[:, RIGHT] = 1.0
    table = TensorDictModule(
        torch.nn.Embedding.from_pretrained(q_table), in_keys=["observation"], out_keys=["action_value"]
    )
    actor = QValueActor(table, in_keys=["observation"], spec=env.action_spec_unbatched)
    td = env.rollout(5, actor, break_when_any_done=False)
    assert (td["action"] == RIGHT).all()
    assert td["next", "position"][:, 0].tolist() == [[3, 1]] * 8  # S is not a slip cell: the first move is sure
