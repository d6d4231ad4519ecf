"""ValueLearner's tabular update rule, through ``update`` on a real cliff episode: each (state, action) pair moves once
by its mean error over the episode (Algorithm 1's episode-mean update), against a brute-force reference."""

import torch
from test_training import config
from torchrl.collectors import Collector

from torchrl_lp.models import QTable
from torchrl_lp.training import first_episodes, make_learner
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.transforms import LoopMaskTransform


def test_tabular_update_moves_each_pair_once_by_its_mean_error():
    cfg = config("algo=mc_lp", "seed=5")
    task = build_task(cfg)
    env = task.make_env(1, 5)
    learner = make_learner(task, env, algo_config(cfg))
    table = next(m for m in learner.greedy.modules() if isinstance(m, QTable)).table
    with torch.no_grad():
        table.copy_(torch.rand(table.shape, generator=torch.Generator().manual_seed(0)))
    torch.manual_seed(5)
    collector = Collector(
        env,
        learner.policy,
        frames_per_batch=task.max_steps,
        total_frames=-1,
        reset_at_each_iter=True,
        auto_register_policy_transforms=False,
    )
    episode = LoopMaskTransform(task.metric)(first_episodes(next(iter(collector))))
    collector.shutdown()
    before = table.detach().clone()
    learner.update(episode)

    states = episode[learner.greedy.in_keys[0]].reshape(-1).tolist()
    actions = episode["action"].reshape(-1).tolist()
    rewards = episode["next", "reward"].reshape(-1).tolist()
    phi = episode["loop_mask"].reshape(-1).tolist()
    targets = [sum(rewards[t:]) * phi[t] for t in range(len(states))]  # MC-LP, gamma = 1: G_t * phi_t
    errors = {}
    for s, a, y in zip(states, actions, targets):
        errors.setdefault((s, a), []).append(y - before[s, a].item())
    assert any(len(e) > 1 for e in errors.values()), "no pair repeats: the rule would be untested"
    expected, per_visit = before.clone(), before.clone()
    for (s, a), e in errors.items():
        expected[s, a] += cfg.algo.lr * sum(e) / len(e)
        per_visit[s, a] += cfg.algo.lr * sum(e)
    torch.testing.assert_close(table.detach(), expected, rtol=0, atol=1e-6)
    assert not torch.allclose(table.detach(), per_visit, atol=1e-6), "a per-visit update would pass too"
