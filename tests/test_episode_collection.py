"""Whole-episode collection (``EpisodeCollector``): each env is stepped only while its episode runs, every stepped frame
is learnt from, and runs on the cliff, ViZDoom and PyBullet envs stay deterministic and resume exactly after SIGKILL."""

import json

import pytest
import torch
from conftest import compose_config, kill_after_first_checkpoint, without_wall_time
from torchrl.envs import GymEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import RandomPolicy
from torchrl.objectives.value import GAE

import torchrl_lp.envs  # noqa: F401  (registers the gymnasium ids)
from torchrl_lp.envs.cliff import SlipCliffEnv
from torchrl_lp.objectives import ClipPPOLPLoss
from torchrl_lp.training import make_learner, train
from torchrl_lp.training.collectors import EpisodeCollector
from torchrl_lp.training.loop import algo_config, build_task, resolve_device
from torchrl_lp.transforms import ExactMatch, LoopMaskTransform

# Small runs of each env: many short iterations, so that a SIGKILL after the first checkpoint lands mid-run.
RUNS = {
    "cliff": [
        "env=cliff",
        "algo=ql_lp",
        "seed=1",
        "train.episodes=160",
        "train.num_envs=4",
        "eval.every=1",
        "checkpoint.every=10",
        "eval.final_episodes=100",
        "eval.final_num_envs=10",
    ],
    "doom": [
        "env=doom",
        "algo=mc_lp",
        "env.kwargs.max_steps=20",
        "train.episodes=8",
        "train.num_envs=2",
        "eval.every=2",
        "eval.episodes=1",
        "eval.num_envs=1",
        "eval.final_episodes=2",
        "eval.final_num_envs=2",
        "checkpoint.every=1",
    ],
    "grasp": [
        "env=grasp",
        "algo=ppo_lp",
        "train.episodes=6",
        "train.num_envs=2",
        "eval.every=2",
        "eval.episodes=1",
        "eval.num_envs=1",
        "eval.final_episodes=2",
        "eval.final_num_envs=1",
        "checkpoint.every=1",
    ],
}


def config(*overrides):
    return compose_config(*overrides, "progress=false", "plots=false")


def test_finished_envs_are_not_stepped_and_every_stepped_frame_is_learnt():
    # Four real gymnasium cliff engines in one SerialEnv: each counts the actions it really took, after its episode too.
    env = SerialEnv(
        4, lambda: TransformedEnv(GymEnv("torchrl_lp/SlipCliff-v0", categorical_action_encoding=True), StepCounter())
    )
    torch.manual_seed(0)
    collector = EpisodeCollector(env, RandomPolicy(env.action_spec), max_steps=30)
    try:
        for seed in range(3):
            collector.set_seed(seed)
            episodes = collector.collect()
            ids = episodes["collector", "traj_ids"]
            lengths = torch.unique_consecutive(ids, return_counts=True)[1]
            engine_steps = [sub.base_env._env.unwrapped._step_count for sub in env._envs]
            assert lengths.tolist() == engine_steps, "an env was stepped after its episode ended"
            assert collector.frames_stepped == episodes.batch_size.numel() == sum(engine_steps)
            done = episodes["next", "done"].reshape(-1)
            assert done.tolist() == [bool(i == len(ids) - 1 or ids[i + 1] != ids[i]) for i in range(len(ids))], (
                "one whole episode per env"
            )
            assert (episodes["step_count"].reshape(-1) == torch.cat([torch.arange(n) for n in lengths])).all(), (
                "each starts at a reset"
            )
            assert ids.unique().tolist() == list(range(4 * seed, 4 * seed + 4)), (
                "trajectory ids never repeat across batches"
            )
    finally:
        collector.shutdown()


def test_collected_episodes_get_exact_loop_masks(brute_force):
    env = SlipCliffEnv(batch_size=[6], seed=0)
    collector = EpisodeCollector(env, RandomPolicy(env.action_spec), max_steps=30)
    transform = LoopMaskTransform(ExactMatch("observation"))
    for _ in range(2):
        episodes = transform(collector.collect())
        done = episodes["next", "done"].reshape(-1).tolist()
        assert episodes["loop_mask"].reshape(-1).tolist() == brute_force(episodes["observation"].tolist(), done)
    collector.shutdown()


def test_unfinished_episodes_are_refused():
    env = SlipCliffEnv(batch_size=[2], seed=0, max_steps=30)
    with pytest.raises(RuntimeError, match=r"env slots \[[0-9, ]+\] were still running after max_steps=2 steps"):
        EpisodeCollector(env, RandomPolicy(env.action_spec), max_steps=2).collect()


@pytest.mark.parametrize(
    "value, message",
    [
        (
            "cuda:7" if not torch.cuda.is_available() else "cuda:999",
            r"device='cuda:\d+', but torch sees \d+ CUDA device\(s\)",
        ),
        ("tpu", r"device must be 'auto', 'cpu', 'cuda' or 'cuda:<index>', got 'tpu'"),
        ("cpu:1", r"got 'cpu:1'"),
    ],
)
def test_a_device_this_machine_lacks_is_refused_before_any_engine_starts(value, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        train(config("env=doom", f"device={value}"), tmp_path)
    assert not (tmp_path / "config.yaml").exists(), "refused after the run started"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")


def test_results_count_env_train_and_eval_frames(tmp_path):
    overrides = ["train.episodes=4", "eval.every=100", "eval.final_episodes=3", "eval.final_num_envs=2"]
    results = train(config(*RUNS["grasp"], *overrides), tmp_path)
    assert results["env_frames"] == results["train_frames"] == results["history"][-1]["frames"] >= 4
    # No evaluation during training; the final one runs 3 episodes on 2 engines, each stopping at its quota: every
    # engine step is a step of a counted episode.
    assert results["eval_frames"] == round(3 * results["mean_episode_length"]) >= 3


# The killed run is a process of its own with the same seed: the resumed result matching the reference (both run in this
# process) also shows that a seed fixes the run across processes.
@pytest.mark.parametrize("env", ["cliff", "doom", "grasp"])
def test_sigkill_then_resume_gives_the_uninterrupted_result(env, tmp_path):
    reference = train(config(*RUNS[env]), tmp_path / "reference")
    run_dir = tmp_path / "killed"
    kill_after_first_checkpoint([*RUNS[env], "progress=false", "plots=false"], run_dir)
    train(config(*RUNS[env], "resume=true"), run_dir)  # what `recipes/train.py ... resume=true` runs, in this process
    result = json.loads((run_dir / "results.json").read_text())
    assert without_wall_time(result["history"]) == without_wall_time(reference["history"])
    assert result["success_rate"] == reference["success_rate"]
    assert (result["env_frames"], result["eval_frames"]) == (reference["env_frames"], reference["eval_frames"])
    if env == "cliff":
        assert result["q_table"] == reference["q_table"]


def test_ppo_update_shares_values_and_the_torso_without_changing_the_math():
    cfg = config("env=cliff", "algo=ppo_lp", "algo.mask_value_target=true")
    task = build_task(cfg)
    env = task.make_env(4, 0)
    learner = make_learner(task, env, algo_config(cfg))
    episodes = LoopMaskTransform(task.metric)(EpisodeCollector(env, learner.policy, max_steps=task.max_steps).collect())
    key = learner.in_key
    reference = episodes.select(key, *[("next", k) for k in (key, "reward", "done", "terminated")])
    learner.write_advantages(episodes, values_from_rollout=True)
    # TorchRL's own GAE, running the full critic over every state and every next state.
    GAE(gamma=cfg.gamma, lmbda=cfg.algo.gae_lambda, value_network=learner.critic)(reference)
    for key in ("advantage", "value_target"):
        torch.testing.assert_close(episodes[key], reference[key], rtol=0, atol=1e-6)
    # The heads' loss on a torso output computed once = ClipPPOLPLoss on the full actor and critic (torso run twice).
    full = ClipPPOLPLoss(
        learner.greedy,
        learner.critic,
        loop_penalty=True,
        mask_value_target=True,
        clip_epsilon=cfg.algo.clip_epsilon,
        entropy_coeff=cfg.algo.entropy_coeff,
        normalize_advantage=cfg.algo.normalize_advantage,
    )
    grads = []
    for parts in (learner.loss(learner.torso(episodes.clone())), full(episodes.clone())):
        learner.optimizer.zero_grad()
        (parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]).backward()
        grads.append(torch.cat([p.grad.reshape(-1) for p in learner.trained]))
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-5, atol=1e-7)
    assert grads[0].abs().sum() > 0
    env.close()
