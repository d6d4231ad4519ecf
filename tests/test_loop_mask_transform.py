"""LoopMaskTransform with real TorchRL collectors, replay buffers and envs (gymnasium FrozenLake, slippery)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, SerialEnv, StepCounter, TransformedEnv

from conftest import brute_force_loop_mask
from torchrl_lp.transforms import ExactMatch, LoopMaskTransform


def make_env(num_envs=3, seed=0):
    """A real gymnasium env with loops (slippery FrozenLake), batched, with a step counter to identify transitions."""
    base = SerialEnv(num_envs, lambda: GymEnv("FrozenLake-v1", categorical_action_encoding=True))
    env = TransformedEnv(base, StepCounter())
    env.set_seed(seed)
    return env


def assert_complete_episodes_exact(batch):
    """Every emitted trajectory is a whole episode (steps 0..L-1, done only at the end) with phi = brute force."""
    flat = batch.reshape(-1)
    trajs = flat["collector", "traj_ids"]
    for traj in trajs.unique().tolist():
        episode = flat[trajs == traj]
        steps = episode["step_count"].squeeze(-1)
        done = episode["next", "done"].squeeze(-1)
        assert steps.tolist() == list(range(len(steps))), "episode is not complete and in time order"
        assert done[-1] and not done[:-1].any()
        expected = brute_force_loop_mask(episode["observation"].tolist(), done.tolist())
        assert episode["loop_mask"].squeeze(-1).tolist() == expected


def test_postproc_holds_back_tails_and_emits_each_transition_once():
    transform = LoopMaskTransform(ExactMatch("observation"))
    collector = Collector(make_env(), None, frames_per_batch=6, total_frames=600, postproc=transform)
    emitted = [batch for batch in collector]
    collector.shutdown()
    out = torch.cat([b for b in emitted if b.batch_size.numel()], 0)
    assert_complete_episodes_exact(out)
    pairs = torch.stack([out["collector", "traj_ids"], out["step_count"].squeeze(-1)], -1)
    assert pairs.unique(dim=0).shape[0] == pairs.shape[0], "a transition was emitted twice"
    assert out.batch_size.numel() + transform.pending_transitions == 600, "a transition was lost"
    assert transform.pending_transitions < 3 * 100  # at most the unfinished tail of each of the 3 envs
    assert not (~out["loop_mask"]).all() and (~out["loop_mask"]).any()  # slippery FrozenLake has some loops
    assert transform.loop_rate == pytest.approx(float((~out["loop_mask"]).float().mean()))


def test_replay_buffer_attaches_on_extend_and_sample_passes_through():
    transform = LoopMaskTransform(ExactMatch("observation"))
    rb = ReplayBuffer(storage=LazyTensorStorage(1000), transform=transform)
    collector = Collector(make_env(seed=1), None, frames_per_batch=6, total_frames=300)
    for batch in collector:
        rb.extend(batch)
    collector.shutdown()
    stored = rb[: len(rb)]
    assert len(rb) + transform.pending_transitions == 300
    assert_complete_episodes_exact(stored)
    sample, info = rb.sample(32, return_info=True)
    assert torch.equal(sample["loop_mask"], stored["loop_mask"][info["index"]])
    # Sampled data without a mask is never masked on the fly: random transitions have no episode.
    with pytest.raises(KeyError, match="never recomputed on sampled"):
        transform(stored[:5].exclude("loop_mask"))


@pytest.mark.parametrize("traj_format", ["cat", "padded"])
def test_whole_episode_batches_keep_their_shape(traj_format):
    transform = LoopMaskTransform(ExactMatch("observation"))
    collector = Collector(make_env(seed=2), None, frames_per_batch=6, trajs_per_batch=4, traj_format=traj_format, total_frames=204)
    for batch in collector:
        out = transform(batch)
        assert out.shape == batch.shape and transform.pending_transitions == 0
        if traj_format == "padded":
            valid = out["collector", "mask"]
            assert not out["loop_mask"].squeeze(-1)[~valid].any()  # padding gets phi = False
            out = out[valid]
        assert_complete_episodes_exact(out)
    collector.shutdown()


def test_compose_with_other_offline_transforms():
    collector = Collector(make_env(seed=3), None, frames_per_batch=30, trajs_per_batch=3, traj_format="cat", total_frames=60)
    batch = next(iter(collector))
    collector.shutdown()
    out = Compose(LoopMaskTransform(ExactMatch("observation"), dtype=torch.float32))(batch)
    assert out["loop_mask"].dtype == torch.float32 and set(out["loop_mask"].unique().tolist()) <= {0.0, 1.0}


def test_strict_mode_raises_on_cut_episodes():
    collector = Collector(make_env(seed=4), None, frames_per_batch=6, total_frames=60)
    transform = LoopMaskTransform(ExactMatch("observation"), strict=True)
    with pytest.raises(ValueError, match=r"strict=True.*trajectories \[\d"):
        for batch in collector:
            transform(batch)
    collector.shutdown()


@pytest.mark.parametrize("place", ["direct", "compose", "append"])
def test_refuses_to_be_placed_in_an_env(place):
    env = GymEnv("FrozenLake-v1", categorical_action_encoding=True)
    transform = LoopMaskTransform(ExactMatch("observation"))
    with pytest.raises(ValueError, match="cannot be placed in an env"):
        if place == "direct":
            TransformedEnv(env, transform)
        elif place == "compose":
            TransformedEnv(env, Compose(StepCounter(), transform))
        else:
            TransformedEnv(env, StepCounter()).append_transform(transform)


def _steps(obs, done, trajs):
    n = len(obs)
    return TensorDict(
        {
            "observation": torch.tensor(obs),
            ("next", "done"): torch.tensor(done).reshape(n, 1),
            ("collector", "traj_ids"): torch.tensor(trajs),
        },
        batch_size=[n],
    )


def test_held_tail_is_joined_with_its_continuation():
    transform = LoopMaskTransform(ExactMatch("observation"))
    first = transform(_steps([1, 2, 3, 9], [False, False, False, True], [0, 0, 1, 1]))  # traj 0 unfinished
    assert first["collector", "traj_ids"].tolist() == [1, 1] and transform.pending_transitions == 2
    second = transform(_steps([1, 4], [False, True], [0, 0]))  # traj 0: 1 2 1 4 -> step 1 inside a loop
    assert second["observation"].tolist() == [1, 2, 1, 4]
    assert second["loop_mask"].squeeze(-1).tolist() == [True, False, True, True]
    assert transform.pending_transitions == 0


@pytest.mark.parametrize("big", [2**40, -3])
def test_ended_ids_outside_the_collector_range_are_remembered_too(big):
    transform = LoopMaskTransform(ExactMatch("observation"))
    transform(_steps([1, 2], [False, True], [big, big]))
    transform(_steps([1, 2], [False, True], [7, 7]))
    with pytest.raises(ValueError, match="continue after their episode ended"):
        transform(_steps([3], [True], [big]))


def test_trajectory_id_going_back_to_an_ended_episode_is_an_error():
    transform = LoopMaskTransform(ExactMatch("observation"))
    transform(_steps([1, 2], [False, True], [5, 5]))
    with pytest.raises(ValueError, match=r"trajectory id\(s\) \[5\] continue after their episode ended"):
        transform(_steps([3], [True], [5]))
    with pytest.raises(ValueError, match=r"\[7\] continue after"):
        transform(_steps([1, 2, 3], [True, False, True], [7, 7, 7]))


def test_rows_without_trajectory_ids():
    transform = LoopMaskTransform(ExactMatch("observation"))
    rows = TensorDict(
        {"observation": torch.tensor([[1, 2, 1, 3], [4, 4, 4, 4]]), ("next", "done"): torch.tensor([[False, False, False, True], [False, True, False, True]]).unsqueeze(-1)},
        batch_size=[2, 4],
    )
    cut = rows.clone()
    out = transform(rows)
    assert out.shape == (2, 4)
    assert out["loop_mask"].squeeze(-1).tolist() == [[True, False, True, True], [True, True, True, True]]
    cut["next", "done"][1, -1] = False
    with pytest.raises(ValueError, match=r"rows \[1\] end with an unfinished episode"):
        LoopMaskTransform(ExactMatch("observation"))(cut)


def test_bad_input_names_the_key_or_shape():
    transform = LoopMaskTransform(ExactMatch("observation"))
    with pytest.raises(KeyError, match=r"no done entry \('next', 'done'\)"):
        transform(TensorDict({"observation": torch.zeros(3, dtype=torch.int64)}, batch_size=[3]))
    with pytest.raises(KeyError, match="reads the key .*observation"):
        transform(TensorDict({"obs": torch.zeros(3, dtype=torch.int64), ("next", "done"): torch.ones(3, 1, dtype=torch.bool)}, batch_size=[3]))
    with pytest.raises(ValueError, match=r"\('next', 'done'\) must have shape \[3\]"):
        transform(TensorDict({"observation": torch.zeros(3, dtype=torch.int64), ("next", "done"): torch.ones(3, 2, dtype=torch.bool)}, batch_size=[3]))
    with pytest.raises(TypeError, match="KeyedMetric or a PairwiseMetric"):
        LoopMaskTransform(lambda td: td)
    empty = transform(_steps([], [], []))
    assert empty["loop_mask"].shape == (0, 1)
