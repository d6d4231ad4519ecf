"""The exact success oracle (finite-horizon optimum) against a plain-Python value iteration, measured in the same run.

Targets (issue 15): gymnasium's 8x8 FrozenLake (slippery) with a 200-step limit well under 1 s, and a random
10,000-state, 200-step model in seconds. Also timed: the cliff task's per-iteration hook (the exact success of a
Q-table's greedy policy, logged every training iteration; target well under 1 ms) against a plain-Python evaluation.
Both are solved by :func:`torchrl_lp.analysis.optimal_success_rate` (vectorised over states and actions, a Python loop
over time steps only) and by the plain-Python baseline below (loops over time, states, actions and outcomes). On the
large model the baseline runs ``--python-steps`` of the backward steps and its time is scaled to the whole horizon
(every step does the same work); the two agree to 1e-12 on the steps both ran.

Each figure is the best of ``--repeats`` timings (the machine may be shared; the load average is printed). Run:
``python benchmarks/bench_oracle.py [--states 10000] [--steps 200] [--outcomes 4] [--python-steps 10] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import torch
from _timing import best_times  # noqa: E402

from torchrl_lp.analysis import FiniteMDP, optimal_success_rate
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, parse_layout
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch

DEFAULT_START = parse_layout(DEFAULT_LAYOUT).start_cell


def random_model(n_states: int, *, n_actions: int, n_outcomes: int, max_steps: int, seed: int = 0) -> FiniteMDP:
    """Random sparse dynamics: 1 % goal states, 5 % failure states, start in state 0."""
    generator = torch.Generator().manual_seed(seed)
    next_states = torch.randint(0, n_states, (n_states, n_actions, n_outcomes), generator=generator)
    probs = torch.rand(n_states, n_actions, n_outcomes, generator=generator, dtype=torch.float64) + 0.01
    kind = torch.rand(n_states, generator=generator)
    goal, failure = kind < 0.01, (kind >= 0.01) & (kind < 0.06)
    goal[0] = failure[0] = False
    return FiniteMDP.from_table(
        (next_states, probs / probs.sum(-1, keepdim=True)), goal=goal, failure=failure, start=0, max_steps=max_steps
    )


def python_value_iteration(table, goal: list[bool], terminal: list[bool], steps: int) -> list[float]:
    """``steps`` backward finite-horizon steps from the terminal values: ``V(s) = max_a sum_k p * V(s')``, plain Python.
    ``table[s][a]`` is ``(next_states, probs)``."""
    values = [1.0 if g else 0.0 for g in goal]
    for _ in range(steps):
        new = list(values)
        for state, actions in enumerate(table):
            if terminal[state]:
                continue
            best = 0.0
            for next_states, probs in actions:
                q = 0.0
                for next_state, prob in zip(next_states, probs):
                    q += prob * values[next_state]
                if q > best:
                    best = q
            new[state] = best
        values = new
    return values


def python_policy_evaluation(
    table, goal: list[bool], terminal: list[bool], policy: list[int], steps: int
) -> list[float]:
    """The success probability from every state of a deterministic policy within ``steps`` actions, plain Python (the
    hook's baseline)."""
    values = [1.0 if g else 0.0 for g in goal]
    for _ in range(steps):
        values = [
            values[s] if terminal[s] else sum(p * values[n] for n, p in zip(*table[s][policy[s]]))
            for s in range(len(table))
        ]
    return values


def compare_hook(repeats: int) -> None:
    task = make_task("cliff", metric=ExactMatch("observation"))
    mdp = FiniteMDP.from_cliff(DEFAULT_LAYOUT, p_slip=0.1, max_steps=task.max_steps)
    q_table = torch.rand(mdp.n_states, mdp.n_actions, generator=torch.Generator().manual_seed(0))
    table = [list(zip(ns, ps)) for ns, ps in zip(mdp.next_states.tolist(), mdp.probs.tolist())]
    goal, terminal, policy = mdp.goal.tolist(), mdp.terminal.tolist(), q_table.argmax(-1).tolist()
    reference = python_policy_evaluation(table, goal, terminal, policy, mdp.max_steps)[DEFAULT_START]
    assert abs(task.exact_success(q_table) - reference) < 1e-12, "the cliff hook and the plain-Python evaluation differ"
    rounds = 200
    hook, python = best_times(
        lambda: [task.exact_success(q_table) for _ in range(rounds)],
        lambda: [python_policy_evaluation(table, goal, terminal, policy, mdp.max_steps) for _ in range(rounds)],
        repeats=repeats,
    )
    print(f"cliff Task.exact_success (greedy Q-table, S={mdp.n_states}, T={mdp.max_steps}), per call:")
    print(f"  hook (vectorised)            {hook / rounds * 1e3:9.4f} ms")
    print(f"  plain-Python evaluation      {python / rounds * 1e3:9.4f} ms")
    print(f"  speed-up                     {python / hook:9.1f}x")


def compare(name: str, mdp: FiniteMDP, python_steps: int, repeats: int) -> None:
    table = [list(zip(ns, ps)) for ns, ps in zip(mdp.next_states.tolist(), mdp.probs.tolist())]
    goal, terminal = mdp.goal.tolist(), mdp.terminal.tolist()
    python_steps = min(python_steps, mdp.max_steps)
    solution = optimal_success_rate(mdp)
    reference = python_value_iteration(table, goal, terminal, python_steps)
    difference = (
        (solution.values[mdp.max_steps - python_steps] - torch.tensor(reference, dtype=torch.float64)).abs().max()
    )
    assert difference < 1e-12, f"{name}: the oracle and the plain-Python value iteration differ by {difference:.3e}"
    vectorised, python = best_times(
        lambda: optimal_success_rate(mdp),
        lambda: python_value_iteration(table, goal, terminal, python_steps),
        repeats=repeats,
    )
    python_full = python * mdp.max_steps / python_steps
    scaled = "" if python_steps == mdp.max_steps else f" (scaled from {python_steps} of {mdp.max_steps} steps)"
    print(
        f"{name}: S={mdp.n_states} A={mdp.n_actions} K={mdp.next_states.shape[-1]} T={mdp.max_steps}; "
        f"optimum {solution.success_rate:.6f}"
    )
    print(f"  oracle (vectorised)          {vectorised:9.4f} s")
    print(f"  plain-Python value iteration {python_full:9.4f} s{scaled}")
    print(f"  speed-up                     {python_full / vectorised:9.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=10_000, help="states of the random model")
    parser.add_argument("--steps", type=int, default=200, help="step limit of the random model")
    parser.add_argument("--actions", type=int, default=4)
    parser.add_argument("--outcomes", type=int, default=4, help="next states per (state, action) of the random model")
    parser.add_argument(
        "--python-steps", type=int, default=10, help="backward steps the baseline runs on the random model"
    )
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.perf_counter()
    frozen = FiniteMDP.from_gymnasium(gym.make("FrozenLake8x8-v1"))  # slippery, gymnasium's 200-step limit
    compare("FrozenLake 8x8 (slippery)", frozen, python_steps=frozen.max_steps, repeats=args.repeats)
    model = random_model(args.states, n_actions=args.actions, n_outcomes=args.outcomes, max_steps=args.steps)
    compare("random model", model, python_steps=args.python_steps, repeats=args.repeats)
    compare_hook(args.repeats)
    print(
        f"torch threads: 1; load average (1, 5, 15 min): {os.getloadavg()}; total {time.perf_counter() - started:.1f} s"
    )


if __name__ == "__main__":
    main()
