"""``algo.update``: the value learners' update rules against hand-computed tables and a plain-Python reference.

``sequential`` is Algorithm 1 read literally (one SGD step per transition, in time order); ``episode_mean`` moves each
(state, action) pair of an episode once by its mean error, every target read from the table as it was before the
episode.
"""

import pytest
import torch
from tensordict import TensorDict

from torchrl_lp.models import QTable
from torchrl_lp.training.algorithms import ValueLearner
from torchrl_lp.training.configs import make_algo_config
from torchrl_lp.training.tasks import make_task
from torchrl_lp.transforms import ExactMatch


def learner(family, update, *, loop_penalty=False, lr=0.5, gamma=1.0, start=None):
    task = make_task("cliff", metric=ExactMatch("observation"))
    env = task.make_env(1, 0)
    value_learner = ValueLearner(
        task, env, make_algo_config(family, loop_penalty=loop_penalty, gamma=gamma, lr=lr, update=update)
    )
    if start is not None:
        table = next(m for m in value_learner.greedy.modules() if isinstance(m, QTable)).table
        with torch.no_grad():
            table.copy_(start)
    return value_learner


def episodes(states, actions, next_states, rewards, dones, loop_mask=None):
    n = len(states)
    done = torch.tensor(dones).unsqueeze(-1)
    return TensorDict(
        {
            "observation": torch.tensor(states),
            "action": torch.tensor(actions),
            "loop_mask": torch.ones(n, 1, dtype=torch.bool)
            if loop_mask is None
            else torch.tensor(loop_mask).unsqueeze(-1),
            "next": {
                "observation": torch.tensor(next_states),
                "reward": torch.tensor(rewards).unsqueeze(-1),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            },
        },
        [n],
    )


# The episode 0 -right-> 1 -left-> 0 -right-> 1 -down-> goal (reward 1), from a table that is 0 but Q[1, down] = 0.4.
EPISODE = dict(
    states=[0, 1, 0, 1],
    actions=[1, 3, 1, 2],
    next_states=[1, 0, 1, 2],
    rewards=[0.0, 0.0, 0.0, 1.0],
    dones=[False, False, False, True],
)
LOOPS = [True, False, False, True]  # s_0 = s_2 puts t = 1 inside a loop, s_1 = s_3 puts t = 2 inside one


def start_table():
    table = torch.zeros(30, 4)
    table[1, 2] = 0.4
    return table


# By hand, lr 0.5, gamma 1 (entries (0, right), (1, left), (1, down)):
# QL sequential: t0 y = max Q[1] = 0.4 -> Q[0,1] = 0.2; t1 y = max Q[0] = 0.2 -> Q[1,3] = 0.1;
#   t2 y = 0.4 -> Q[0,1] = 0.2 + 0.5 (0.4 - 0.2) = 0.3; t3 y = 1 -> Q[1,2] = 0.4 + 0.5 (1 - 0.4) = 0.7.
# QL episode_mean: targets 0.4, max Q[0] = 0, 0.4, 1 from the old table: Q[0,1] += 0.5 mean(0.4, 0.4) = 0.2,
#   Q[1,3] += 0.5 (0 - 0) = 0, Q[1,2] = 0.7.
# QL-LP sequential (phi 1, 0, 0, 1): t0 -> Q[0,1] = 0.2; t1 y = 0 -> Q[1,3] = 0; t2 y = 0 -> Q[0,1] = 0.2 - 0.1 = 0.1;
#   t3 -> 0.7.
# QL-LP episode_mean: Q[0,1] += 0.5 mean(0.4, 0) = 0.1; Q[1,3] = 0; Q[1,2] = 0.7.
# MC sequential (returns 1, 1, 1, 1): Q[0,1] = 0.5 then 0.75; Q[1,3] = 0.5; Q[1,2] = 0.7.
# MC episode_mean: Q[0,1] += 0.5 mean(1, 1) = 0.5; Q[1,3] = 0.5; Q[1,2] = 0.7.
HAND = {
    ("ql", "sequential", False): (0.3, 0.1, 0.7),
    ("ql", "episode_mean", False): (0.2, 0.0, 0.7),
    ("ql", "sequential", True): (0.1, 0.0, 0.7),
    ("ql", "episode_mean", True): (0.1, 0.0, 0.7),
    ("mc", "sequential", False): (0.75, 0.5, 0.7),
    ("mc", "episode_mean", False): (0.5, 0.5, 0.7),
}


@pytest.mark.parametrize("family, update, loop_penalty", list(HAND))
def test_update_rules_give_the_hand_computed_table(family, update, loop_penalty):
    value_learner = learner(family, update, loop_penalty=loop_penalty, start=start_table())
    value_learner.update(episodes(**EPISODE, loop_mask=LOOPS))
    table = value_learner.q_table()
    expected = start_table()
    expected[0, 1], expected[1, 3], expected[1, 2] = HAND[family, update, loop_penalty]
    torch.testing.assert_close(table, expected)


def reference(table, batch, *, family, update, lr, gamma):
    """The two rules in plain Python, one transition at a time (an independent transcription)."""
    q = table.clone().double()
    rows = [
        (
            int(batch["observation"][t]),
            int(batch["action"][t]),
            int(batch["next", "observation"][t]),
            float(batch["next", "reward"][t]),
            bool(batch["next", "done"][t]),
            float(batch["loop_mask"][t]),
        )
        for t in range(batch.shape[0])
    ]
    episodes_of, current = [], []
    for row in rows:
        current.append(row)
        if row[4]:
            episodes_of.append(current)
            current = []
    for episode in episodes_of:
        returns, g = [], 0.0
        for row in reversed(episode):
            g = row[3] + gamma * g
            returns.insert(0, g)
        old = q.clone()
        errors: dict[tuple[int, int], list[float]] = {}
        for (s, a, s_next, r, done, phi), g in zip(episode, returns):
            source = q if update == "sequential" else old
            y = g * phi if family == "mc" else (r if done else (r + gamma * float(source[s_next].max())) * phi)
            if update == "sequential":
                q[s, a] += lr * (y - q[s, a])
            else:
                errors.setdefault((s, a), []).append(y - float(old[s, a]))
        for (s, a), errs in errors.items():
            q[s, a] += lr * sum(errs) / len(errs)
    return q.float()


@pytest.mark.parametrize("family", ["ql", "mc"])
@pytest.mark.parametrize("update", ["sequential", "episode_mean"])
def test_update_rules_match_a_plain_python_reference_on_random_walks(family, update):
    generator = torch.Generator().manual_seed(7)
    start = torch.rand(30, 4, generator=generator)
    value_learner = learner(family, update, loop_penalty=True, lr=0.3, gamma=0.9, start=start)
    rows = {"states": [], "actions": [], "next_states": [], "rewards": [], "dones": []}
    for length in (7, 4, 9):  # three episodes of a walk over 5 states, so that pairs and states repeat
        walk = torch.randint(0, 5, (length + 1,), generator=generator).tolist()
        rows["states"] += walk[:-1]
        rows["next_states"] += walk[1:]
        rows["actions"] += torch.randint(0, 4, (length,), generator=generator).tolist()
        rows["rewards"] += [0.0] * (length - 1) + [1.0]
        rows["dones"] += [False] * (length - 1) + [True]
    batch = episodes(**rows, loop_mask=(torch.rand(len(rows["states"]), generator=generator) > 0.3).tolist())
    expected = reference(start, batch, family=family, update=update, lr=0.3, gamma=0.9)
    value_learner.update(batch)
    torch.testing.assert_close(value_learner.q_table(), expected)


def test_unknown_update_rule_is_named():
    with pytest.raises(
        ValueError, match=r"algo.update must be one of \['sequential', 'episode_mean', 'minibatch'\], got 'per_episode'"
    ):
        learner("ql", "per_episode")


# ------------------------------------------ the pure core both tabular paths call (torchrl_lp.objectives.functional)


def test_sequential_rule_is_algorithm_1_one_step_per_transition_in_time_order():
    from torchrl_lp.objectives.functional import mean_error_step, update_steps

    steps = update_steps("sequential", 3)
    assert [(s.start, s.stop) for s in steps] == [(0, 1), (1, 2), (2, 3)]
    # Pair 0 visited twice with targets 1 and 0: it moves once per visit, the second step reading the first's result.
    q = torch.zeros(1, 2, dtype=torch.float64)
    pairs, targets = torch.tensor([[0, 1, 0]]), torch.tensor([[1.0, 1.0, 0.0]], dtype=torch.float64)
    for s in steps:
        mean_error_step(q, pairs[:, s], targets[:, s], torch.ones(1, 1, dtype=torch.bool), 0.5)
    assert q.tolist() == [[0.25, 0.5]]  # 0 -> 0.5 -> 0.5 + 0.5 * (0 - 0.5)


def test_episode_mean_rule_moves_each_pair_once_by_its_mean_error():
    from torchrl_lp.objectives.functional import mean_error_step, update_steps

    assert update_steps("episode_mean", 3) == [slice(0, 3)]
    q = torch.tensor([[0.0, 0.0, 7.0]], dtype=torch.float64)
    pairs = torch.tensor([[0, 1, 0, 2]])
    targets = torch.tensor([[1.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
    valid = torch.tensor([[True, True, True, False]])  # the last transition is padding: pair 2 does not move
    mean_error_step(q, pairs, targets, valid, 0.5)
    assert q.tolist() == [[0.25, 0.5, 7.0]]  # pair 0: mean(1 - 0, 0 - 0) = 0.5


def test_unknown_tabular_rule_is_named():
    from torchrl_lp.objectives.functional import update_steps

    with pytest.raises(
        ValueError, match=r"Unknown tabular update rule 'minibatch'; choose one of \['sequential', 'episode_mean'\]"
    ):
        update_steps("minibatch", 3)


def test_ql_target_keeps_terminal_rewards_and_masks_the_rest():
    from torchrl_lp.objectives.functional import loop_penalised_return, loop_penalised_td0_target

    td0 = torch.tensor([1.0, 0.7, 0.7, 0.7])
    phi = torch.tensor([0.0, 0.0, 1.0, 0.5])
    terminated = torch.tensor([True, False, False, False])  # a terminal step keeps r even with phi = 0
    assert loop_penalised_td0_target(td0, phi, terminated=terminated).tolist() == pytest.approx([1.0, 0.0, 0.7, 0.35])
    assert loop_penalised_return(td0, phi).tolist() == pytest.approx([0.0, 0.0, 0.7, 0.35])
