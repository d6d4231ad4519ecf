"""The exact loop-free success against a brute-force enumeration of trajectories, and the study's figures."""

import torch

from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT
from torchrl_lp.mdp.finite_mdp import FiniteMDP
from torchrl_lp.study.figures import (
    loop_free_success,
    plot_loop_rates,
    plot_route_values,
    route_analysis,
    write_q_heatmaps,
)


def brute_force_loop_free_success(mdp, action_probs, state, visited, steps_left):
    """Sum over every trajectory: the probability of entering a goal without re-entering a visited state."""
    if steps_left == 0:
        return 0.0
    total = 0.0
    for action in range(mdp.n_actions):
        for outcome in range(mdp.next_states.shape[-1]):
            p = action_probs[state, action].item() * mdp.probs[state, action, outcome].item()
            following = mdp.next_states[state, action, outcome].item()
            if p == 0 or following in visited or mdp.failure[following]:
                continue
            if mdp.goal[following]:
                total += p
            else:
                total += p * brute_force_loop_free_success(
                    mdp, action_probs, following, visited | {following}, steps_left - 1
                )
    return total


def test_loop_free_success_matches_brute_force():
    mdp = FiniteMDP.from_cliff(["...", ".~.", "S~G", "CCC"], p_slip=0.2, max_steps=7)
    action_probs = torch.rand(mdp.n_states, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    action_probs /= action_probs.sum(-1, keepdim=True)
    start = int(mdp.start.argmax())
    expected = brute_force_loop_free_success(mdp, action_probs, start, {start}, mdp.max_steps)
    assert 0.01 < expected < 0.99
    assert abs(loop_free_success(mdp, action_probs) - expected) < 1e-12


def test_route_analysis_and_figures(tmp_path):
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=30)
    analysis = route_analysis(DEFAULT_LAYOUT, mdp, [0.0, 0.3], p_slip=0.1)
    risky, safe = analysis["short, risky"], analysis["long, safe"]
    # Without exploration a loop-free route keeps its greedy success; exploration costs the long route more.
    assert abs(risky["loop_free_success"][0.0] - 0.9**4) < 1e-12 and abs(safe["loop_free_success"][0.0] - 1.0) < 1e-12
    assert safe["loop_free_success"][0.3] < risky["loop_free_success"][0.3] < risky["exploring_success"][0.3]
    paths = [
        plot_route_values(analysis, {0.3: {"short, risky": (0.3, 0.2, 0.4)}}, tmp_path / "routes.png"),
        plot_loop_rates({"QL-LP": [(0.1, 0.2, 0.7), (0.3, 0.3, 0.65)]}, tmp_path / "loops.png"),
        *write_q_heatmaps(DEFAULT_LAYOUT, {"a": torch.rand(30, 4), "b": torch.rand(30, 30, 4)}, tmp_path, mdp=mdp),
    ]
    assert all(p.is_file() and p.stat().st_size > 1000 for p in paths)
