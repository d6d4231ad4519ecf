"""LoopMaskTransform with real TorchRL collectors, replay buffers and envs (gymnasium FrozenLake, slippery)."""

import copy

import pytest
import torch
from conftest import brute_force_loop_mask
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RenameTransform, SerialEnv, StepCounter, TransformedEnv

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
    torch.manual_seed(0)  # the collector's random actions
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
    torch.manual_seed(1)  # the collector's random actions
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


def test_cut_rows_come_out_flat_even_when_self_contained():
    """A [B, T] collector batch whose episodes all end on its last step is emitted flat like the batches around it,
    so a replay buffer (whose storage takes the first batch's layout) stores both."""
    rows = TensorDict(
        {
            "observation": torch.tensor([[1, 2], [3, 3]]),
            ("next", "done"): torch.tensor([[[False], [True]], [[True], [True]]]),
            ("collector", "traj_ids"): torch.tensor([[0, 0], [1, 2]]),
        },
        [2, 2],
    )
    cut = TensorDict(
        {
            "observation": torch.tensor([[4, 5], [6, 7]]),
            ("next", "done"): torch.tensor([[[False], [True]], [[False], [False]]]),
            ("collector", "traj_ids"): torch.tensor([[3, 3], [4, 4]]),
        },
        [2, 2],
    )
    transform = LoopMaskTransform(ExactMatch("observation"))
    rb = ReplayBuffer(storage=LazyTensorStorage(20), transform=transform)
    rb.extend(rows)
    rb.extend(cut)
    assert len(rb) == 6 and transform.pending_transitions == 2
    assert rb[:6]["observation"].tolist() == [1, 2, 3, 3, 4, 5]
    assert LoopMaskTransform(ExactMatch("observation"))(rows).shape == (4,)  # a postproc too


@pytest.mark.parametrize("traj_format", ["cat", "padded"])
def test_whole_episode_batches_keep_their_shape(traj_format):
    torch.manual_seed(0)  # the collector's random actions
    transform = LoopMaskTransform(ExactMatch("observation"))
    collector = Collector(
        make_env(seed=2), None, frames_per_batch=6, trajs_per_batch=4, traj_format=traj_format, total_frames=204
    )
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
    torch.manual_seed(0)  # the collector's random actions
    collector = Collector(
        make_env(seed=3), None, frames_per_batch=30, trajs_per_batch=6, traj_format="cat", total_frames=-1
    )
    batch = next(iter(collector))
    collector.shutdown()
    composed = Compose(
        LoopMaskTransform(ExactMatch("observation"), dtype=torch.float32), RenameTransform(["loop_mask"], ["phi"])
    )
    out = composed(batch.clone())
    assert out["phi"].dtype == torch.float32 and "loop_mask" not in out.keys()
    exact = out.clone().rename_key_("phi", "loop_mask")
    exact["loop_mask"] = exact["loop_mask"].bool()
    assert_complete_episodes_exact(exact)  # the composed mask is the brute-force one, loops included
    assert (out["phi"] == 0).any() and (out["phi"] == 1).any()


def test_strict_mode_raises_on_cut_episodes():
    torch.manual_seed(0)  # the collector's random actions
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
    transform(
        _steps([1, 2, 5], [False, True, False], [7, 7, min(big, 0) - 1])
    )  # an older id is still open: big may recur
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
        {
            "observation": torch.tensor([[1, 2, 1, 3], [4, 4, 4, 4]]),
            ("next", "done"): torch.tensor([[False, False, False, True], [False, True, False, True]]).unsqueeze(-1),
        },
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
        transform(
            TensorDict(
                {"obs": torch.zeros(3, dtype=torch.int64), ("next", "done"): torch.ones(3, 1, dtype=torch.bool)},
                batch_size=[3],
            )
        )
    with pytest.raises(ValueError, match=r"\('next', 'done'\) must have shape \[3\]"):
        transform(
            TensorDict(
                {
                    "observation": torch.zeros(3, dtype=torch.int64),
                    ("next", "done"): torch.ones(3, 2, dtype=torch.bool),
                },
                batch_size=[3],
            )
        )
    with pytest.raises(TypeError, match="KeyedMetric or a PairwiseMetric"):
        LoopMaskTransform(lambda td: td)
    empty = transform(_steps([], [], []))
    assert empty["loop_mask"].shape == (0, 1)


def test_an_env_that_never_ends_raises_at_the_pending_bound():
    transform = LoopMaskTransform(ExactMatch("observation"), max_pending_transitions=8)
    for start in range(0, 8, 4):  # 8 held-back transitions: at the bound, still fine
        transform(_steps(list(range(start, start + 4)), [False] * 4, [0] * 4))
    assert transform.pending_transitions == 8
    with pytest.raises(
        RuntimeError, match=r"9 transitions of unfinished trajectories \[0\] .*max_pending_transitions=8"
    ):
        transform(_steps([9], [False], [0]))
    assert transform.pending_transitions == 8, "a refused batch changed the state"
    with pytest.raises(ValueError, match="max_pending_transitions must be a positive integer, got 0"):
        LoopMaskTransform(ExactMatch("observation"), max_pending_transitions=0)


def test_ended_ids_are_forgotten_once_they_cannot_recur():
    torch.manual_seed(0)  # the collector's random actions
    transform = LoopMaskTransform(ExactMatch("observation"))
    collector = Collector(make_env(seed=5), None, frames_per_batch=6, total_frames=1200)
    episodes, largest_record, reuse_caught = 0, 0, False
    for batch in collector:
        out = transform(batch)
        episodes += int(out["next", "done"].sum())
        largest_record = max(largest_record, transform.remembered_ended_ids)
        open_ids = [batch["collector", "traj_ids"].reshape(-1)]
        if transform._held is not None:
            open_ids.append(transform._held["collector", "traj_ids"])
        assert (transform._ended_ids >= torch.cat(open_ids).min()).all()
        if not reuse_caught and out.batch_size.numel() and transform.remembered_ended_ids:
            # A remembered (recent) id still catches a reuse: replay the last emitted step on a copy of the transform.
            last = out.reshape(-1)[-1:].exclude("loop_mask")
            recent = int(last["collector", "traj_ids"])
            assert recent in transform._ended_ids.tolist()
            with pytest.raises(ValueError, match=rf"\[{recent}\] continue after their episode ended"):
                copy.deepcopy(transform)(last)
            reuse_caught = True
    collector.shutdown()
    assert reuse_caught and episodes > 100 and largest_record < 20, (reuse_caught, episodes, largest_record)


def test_padding_key_is_configurable():
    torch.manual_seed(0)  # the collector's random actions
    collector = Collector(
        make_env(seed=6), None, frames_per_batch=6, trajs_per_batch=4, traj_format="padded", total_frames=60
    )
    batch = next(iter(collector))
    collector.shutdown()
    expected = LoopMaskTransform(ExactMatch("observation"))(batch.clone())["loop_mask"]
    renamed = batch.clone()
    renamed["valid"] = renamed.pop(("collector", "mask"))
    transform = LoopMaskTransform(ExactMatch("observation")).set_keys(padding_mask="valid", loop_mask="phi")
    assert torch.equal(transform(renamed)["phi"], expected) and not expected.all()
    assert torch.equal(
        LoopMaskTransform(ExactMatch("observation"), padding_key="valid")(renamed.clone())["loop_mask"], expected
    )
    assert transform.out_keys == ["phi"]
    with pytest.raises(ValueError, match=r"unknown key name\(s\) \['mask'\]"):
        transform.set_keys(mask="valid")


def _memmap_buffer(path):
    from torchrl.data import LazyMemmapStorage, SliceSampler

    transform = LoopMaskTransform(ExactMatch("observation"))
    sampler = SliceSampler(num_slices=2, traj_key=("collector", "traj_ids"), strict_length=False)
    return ReplayBuffer(
        storage=LazyMemmapStorage(1000, scratch_dir=path), sampler=sampler, transform=transform, batch_size=8
    ), transform


# A resuming user's lazy storage is uninitialised when the checkpoint loads, which TorchRL warns about; the test checks
# that the load is complete.
@pytest.mark.filterwarnings("ignore:Loading the storage on an uninitialized TensorDict:UserWarning")
def test_checkpoint_mid_episode_masks_the_continued_episode_with_its_prefix(tmp_path):
    torch.manual_seed(0)  # the collector's random actions
    collector = Collector(make_env(seed=7), None, frames_per_batch=6, total_frames=240)
    batches = [batch for batch in collector]
    collector.shutdown()
    reference, _ = _memmap_buffer(tmp_path / "reference")
    for batch in batches:
        reference.extend(batch.clone())
    rb, transform = _memmap_buffer(tmp_path / "first")
    for batch in batches[:13]:
        rb.extend(batch.clone())
    assert transform.pending_transitions > 0, "no episode is open at the checkpoint"
    torch.save(rb.state_dict(), tmp_path / "rb.pt")
    restored, restored_transform = _memmap_buffer(tmp_path / "second")
    restored.load_state_dict(torch.load(tmp_path / "rb.pt", weights_only=True))
    assert restored_transform.pending_transitions == transform.pending_transitions
    assert restored_transform.processed_transitions == transform.processed_transitions
    for batch in batches[13:]:
        restored.extend(batch.clone())
    stored = restored[: len(restored)]
    assert len(restored) == len(reference) and len(restored) + restored_transform.pending_transitions == 240
    assert_complete_episodes_exact(stored)
    assert torch.equal(stored["loop_mask"], reference[: len(reference)]["loop_mask"])
    assert restored_transform.loop_rate == reference.transform[0].loop_rate
    sample, info = restored.sample(return_info=True)  # TorchRL's SliceSampler on the memmap storage still works
    assert torch.equal(sample["loop_mask"], stored["loop_mask"][info["index"]])
    assert sample["collector", "traj_ids"].unique().numel() <= 2
