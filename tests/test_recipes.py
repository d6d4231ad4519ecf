"""The recipes as a user runs them: a run directory per override set, a finished run never touched by a rerun,
``compare.py`` on folders above runs, ``--help``, ``evaluate.py`` with a video on each real env, a user's own env.
A test's first run goes through a subprocess, as a user starts it; what follows it (a refused rerun, a second sweep),
``--help``, ``evaluate.py`` and ``compare.py`` run in this process (see ``conftest.run_script_in_process``)."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import compose_config as config
from conftest import run_script_in_process
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from torchrl_lp.recipes import CONFIG_DIR
from torchrl_lp.training import train, validate_config
from torchrl_lp.training.algorithms import make_learner
from torchrl_lp.training.checkpoint import load_checkpoint
from torchrl_lp.training.evaluate_checkpoint import evaluate_run, record_frames
from torchrl_lp.training.loggers import VIDEO_FPS
from torchrl_lp.training.loop import algo_config, build_task
from torchrl_lp.training.run_dir import EVALUATION_FILE, claim_run_dir

ROOT = Path(__file__).resolve().parents[1]
SMALL = [
    "train.episodes=8",
    "train.num_envs=4",
    "eval.every=2",
    "eval.final_episodes=20",
    "eval.final_num_envs=10",
    "progress=false",
    "plots=false",
]
ENGINE_TINY = {
    "doom": ["env=doom", "env.kwargs.max_steps=20", "algo=ppo_lp"],
    "grasp": ["env=grasp", "env.kwargs.max_steps=8", "algo=ppo_lp"],
}
ENGINE_COMMON = [
    "train.episodes=1",
    "train.num_envs=1",
    "eval.every=1",
    "eval.episodes=1",
    "eval.num_envs=1",
    "eval.final_episodes=1",
    "eval.final_num_envs=1",
    "progress=false",
    "plots=false",
]


def recipe(script, *args, cwd, env=None):
    return subprocess.run(
        [sys.executable, str(ROOT / "recipes" / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *(env or [])])},
    )


def git(*args):
    """``git *args``'s output in this checkout."""
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True).stdout.strip()


def test_the_same_command_twice_keeps_the_first_result_and_says_what_to_do(tmp_path):
    first = recipe("train.py", *SMALL, cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    (results,) = tmp_path.glob("outputs/**/results.json")
    run_dir = results.parent
    assert run_dir.relative_to(tmp_path).parts[:3] == ("outputs", "cliff", "ql_lp_gamma1.0") and run_dir.name == "seed0"
    assert f"run dir: {run_dir}" in first.stdout and f"-> {results}" in first.stdout
    provenance = json.loads(results.read_text())["provenance"]
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    assert (provenance["commit"], provenance["dirty"]) == (git("rev-parse", "HEAD"), dirty), "this checkout's commit"
    assert provenance["overrides"] == SMALL and provenance["command"] == [str(ROOT / "recipes" / "train.py"), *SMALL]
    before = {path: path.read_bytes() for path in run_dir.rglob("*") if path.is_file()}
    second = run_script_in_process(ROOT / "recipes" / "train.py", *SMALL, cwd=tmp_path)  # refused before training
    assert second.returncode != 0
    assert "is not empty" in second.stderr and "resume=true" in second.stderr and "overwrite=true" in second.stderr
    assert {path: path.read_bytes() for path in run_dir.rglob("*") if path.is_file()} == before, (
        "the refused run touched a file"
    )
    train(config(*SMALL, "overwrite=true", "algo=mc"), run_dir)  # overwrite: the old run is deleted, not mixed in
    assert json.loads(results.read_text())["algo"] == "mc" and len(list(run_dir.glob("*/scalars/loss.csv"))) == 1
    compare = run_script_in_process(ROOT / "recipes" / "compare.py", str(run_dir), "--out", "cmp.png", cwd=tmp_path)
    assert compare.returncode == 0, compare.stderr[-2000:]
    assert "MC gamma=1.0 seed=0" in compare.stdout and "MC-LP" not in compare.stdout, (
        "the table names the run by its algorithm"
    )


def test_each_override_set_gets_its_own_directory_and_compare_reads_the_folder_above(tmp_path):
    sweep = recipe("train.py", "-m", "algo=mc_lp", "algo.lr=0.05", "gamma=0.9,1.0", "seed=0,1", *SMALL, cwd=tmp_path)
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    runs = sorted(
        path.parent.relative_to(tmp_path / "outputs").as_posix() for path in tmp_path.glob("outputs/**/results.json")
    )
    suffix = "eval.every:2+eval.final_episodes:20+eval.final_num_envs:10+train.episodes:8+train.num_envs:4"
    assert runs == [f"cliff/mc_lp_gamma{g}/algo.lr:0.05+{suffix}/seed{s}" for g in ("0.9", "1.0") for s in (0, 1)]
    assert [json.loads((tmp_path / "outputs" / run / "results.json").read_text())["seed"] for run in runs] == [
        0,
        1,
        0,
        1,
    ]
    before = {path: path.read_bytes() for path in tmp_path.glob("outputs/**/results.json")}
    overlapping = run_script_in_process(
        ROOT / "recipes" / "train.py", "-m", "algo=mc_lp", "algo.lr=0.05,0.02", "gamma=1.0", *SMALL, cwd=tmp_path
    )  # a second sweep: the first went through a subprocess
    assert overlapping.returncode != 0 and "is not empty" in overlapping.stderr, "the finished lr=0.05 run is refused"
    assert (tmp_path / f"outputs/cliff/mc_lp_gamma1.0/algo.lr:0.02+{suffix}/seed0/results.json").is_file(), (
        "the sweep's new run ran"
    )
    assert all(path.read_bytes() == content for path, content in before.items())
    compare = run_script_in_process(
        ROOT / "recipes" / "compare.py",
        "outputs/cliff",
        "outputs/cliff/mc_lp_gamma1.0",
        "--out",
        "cmp.png",
        cwd=tmp_path,
    )
    assert compare.returncode == 0, compare.stderr[-2000:]
    assert compare.stdout.count("MC-LP gamma=") == 5, "each run once, though two arguments hold the gamma-1 runs"
    assert compare.stdout.count("MC-LP gamma=0.9 seed=1") == 1 and (tmp_path / "cmp.png").stat().st_size > 0
    missing = run_script_in_process(ROOT / "recipes" / "compare.py", "outputs/nothing", cwd=tmp_path)
    assert missing.returncode != 0 and "no results.json in or below: outputs/nothing" in missing.stderr


def test_help_lists_the_real_choices_of_each_group(tmp_path):
    result = run_script_in_process(ROOT / "recipes" / "train.py", "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert (
        "env: cliff | doom | frozenlake | grasp" in result.stdout
        and "algo: mc | mc_lp | ppo | ppo_lp | ql | ql_lp" in result.stdout
    )
    assert "logger: csv | tensorboard | wandb" in result.stdout and "collector: multisync | ray | sync" in result.stdout
    assert "_shared" not in result.stdout and "env_algo" not in result.stdout


@pytest.mark.parametrize("env", ["cliff", "doom", "grasp"])
@pytest.mark.parametrize("family", ["ql", "mc", "ppo"])
def test_an_lp_alias_is_its_family_with_loop_penalty(env, family):
    alias = OmegaConf.to_container(config(f"env={env}", f"algo={family}_lp"), resolve=True)
    spelled_out = OmegaConf.to_container(config(f"env={env}", f"algo={family}", "algo.loop_penalty=true"), resolve=True)
    assert alias == spelled_out and alias["algo"]["loop_penalty"] is True
    assert alias["algo"]["name"] == f"{family}_lp", (
        "results.json's algo and the run directory, however LP was asked for"
    )
    plain = OmegaConf.to_container(config(f"env={env}", f"algo={family}"), resolve=True)
    assert plain["algo"]["loop_penalty"] is False and plain["algo"]["name"] == family
    if (env, family) == ("grasp", "ppo"):  # env_algo/grasp_ppo.yaml: LP on the critic too, only for PPO-LP
        assert alias["algo"]["mask_value_target"] is True and plain["algo"]["mask_value_target"] is False
    if env == "doom":  # env_algo/doom_<family>.yaml, through the alias as through the family's file
        assert alias["algo"]["minibatch_size"] == 64 and alias["train"]["num_envs"] == 1


def test_an_env_with_per_algo_settings_refuses_a_family_without_its_file(tmp_path):
    conf = tmp_path / "conf"
    shutil.copytree(CONFIG_DIR, conf)
    (conf / "env_algo" / "doom_mc.yaml").unlink()
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["env=doom", "algo=mc_lp"])
    message = (
        r"env=doom sets per-algorithm settings \(torchrl_lp/recipes/conf/env_algo/doom_<family>.yaml\), but none for "
        r"the mc family of algo=mc_lp: add env_algo/doom_mc.yaml there \(or to your --config-dir\)"
    )
    with pytest.raises(ValueError, match=message):
        validate_config(cfg)
    validate_config(config("env=cliff", "algo=mc_lp"))  # an env without per-algo settings needs no file


def test_claim_run_dir_refuses_resumes_and_overwrites_only_runs(tmp_path):
    run_dir = claim_run_dir(tmp_path / "run", resume=False, overwrite=False)
    (run_dir / "checkpoint.pt").write_bytes(b"x")
    with pytest.raises(FileExistsError, match=r"is not empty \(it holds checkpoint.pt\); nothing in it was changed"):
        claim_run_dir(run_dir, resume=False, overwrite=False)
    assert (
        claim_run_dir(run_dir, resume=True, overwrite=False) == run_dir
        and (run_dir / "checkpoint.pt").read_bytes() == b"x"
    )
    with pytest.raises(ValueError, match="resume=true and overwrite=true contradict each other"):
        claim_run_dir(run_dir, resume=True, overwrite=True)
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "mine.txt").write_text("keep")
    with pytest.raises(
        FileExistsError, match="overwrite=true refuses to delete .*notes: it holds none of a run's files"
    ):
        claim_run_dir(tmp_path / "notes", resume=False, overwrite=True)
    assert (tmp_path / "notes" / "mine.txt").read_text() == "keep"


def test_train_refuses_a_finished_run_directory_before_building_anything(tmp_path):
    train(config(*SMALL, "algo=ql"), tmp_path)
    before = (tmp_path / "results.json").read_bytes()
    with pytest.raises(FileExistsError, match="resume=true to continue"):
        train(config(*SMALL, "algo=mc"), tmp_path)
    assert (tmp_path / "results.json").read_bytes() == before
    hparams = next(tmp_path.glob("*/texts/hparams0.txt")).read_text()
    assert "algo.lr: 0.1" in hparams and "env.name: cliff" in hparams, (
        "the resolved config is logged as hyper-parameters"
    )


def decoded_video(path) -> np.ndarray:
    """The frames ``[T, H, W, 3]`` of an MP4 (decoded by ffmpeg) or a GIF (by Pillow)."""
    return iio.imread(path, plugin="FFMPEG" if str(path).endswith(".mp4") else "pillow", index=None)[..., :3]


def video_frames(evaluation) -> np.ndarray:
    """The decoded frames of an evaluation's MP4, as many as it recorded."""
    assert evaluation["video"].endswith(".mp4") and evaluation["video_note"] == "", evaluation
    frames = decoded_video(evaluation["video"])
    assert frames.dtype == np.uint8 and frames.shape[0] == evaluation["video_frames"]
    return frames


def test_evaluate_recipe_on_the_cliff_writes_evaluate_json_and_a_video(tmp_path):
    run_dir = tmp_path / "run"
    train(config(*SMALL, "algo=ql_lp", "train.episodes=40"), run_dir)
    result = run_script_in_process(
        ROOT / "recipes" / "evaluate.py",
        f"run_dir={run_dir}",
        "episodes=30",
        "num_envs=5",
        "video=true",
        "video_episodes=2",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    evaluation = json.loads((run_dir / EVALUATION_FILE).read_text())
    assert evaluation["episodes"] == 30 and evaluation["checkpoint_episodes"] == 40 and evaluation["env"] == "cliff"
    assert evaluation["ci_low"] <= evaluation["success_rate"] <= evaluation["ci_high"]
    assert evaluation["successes"] == round(evaluation["success_rate"] * 30)
    assert (
        evaluation["video"] == str(run_dir / "evaluate.mp4") and f"video: {run_dir / 'evaluate.mp4'}" in result.stdout
    )
    frames = video_frames(evaluation)
    assert frames.shape[1:] == (80, 96, 3) and frames.shape[0] >= 4, "two episodes, each a first and a last frame"
    # The same episodes recorded again (the evaluation's seed) are what the file shows, frame by frame: each decoded
    # frame is nearest to the recorded frame at its own index (or one identical to it), whatever H.264's loss.
    cfg = OmegaConf.load(run_dir / "config.yaml")
    task = build_task(cfg)
    learner = make_learner(task, task.eval_env(1, 0), algo_config(cfg))
    learner.load_state_dict(load_checkpoint(run_dir / "checkpoint.pt")["learner"])
    recorded = record_frames(task, learner, episodes=2, seed=0, exploration="deterministic").numpy()
    assert recorded.shape == frames.shape and len(np.unique(recorded, axis=0)) >= 2, "the agent moves"
    flat = lambda video: video.reshape(len(video), -1).astype(np.float32)  # noqa: E731
    distance = np.abs(flat(frames)[:, None] - flat(recorded)[None]).mean(axis=-1)  # [decoded, recorded]
    assert (recorded[distance.argmin(axis=1)] == recorded).all(), "a frame is out of place"
    assert distance.diagonal().max() < 8, "mean absolute error per frame, of 255"
    assert f"success {evaluation['success_rate']:.3f}" in result.stdout


@pytest.mark.parametrize("env_name", ["doom", "grasp"])
def test_evaluate_records_a_video_on_each_engine_env(env_name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # ViZDoom writes _vizdoom.ini into the working directory
    train(config(*ENGINE_TINY[env_name], *ENGINE_COMMON), tmp_path / "run")
    evaluation = evaluate_run(tmp_path / "run", episodes=2, num_envs=1, seed=0, video_episodes=1)
    assert evaluation["episodes"] == 2 and 0.0 <= evaluation["success_rate"] <= 1.0
    frames = video_frames(evaluation)
    assert frames.shape[1:] == (64, 64, 3) and frames.shape[0] >= 2 and frames.std() > 0, "real rendered frames"


def test_tensorboard_gets_the_video_too(tmp_path):
    run_dir = tmp_path / "run"
    train(config(*SMALL, "algo=ql_lp", "train.episodes=16"), run_dir)
    evaluation = evaluate_run(run_dir, episodes=4, num_envs=2, seed=0, video_episodes=2, logger="tensorboard")
    mp4 = video_frames(evaluation)
    # the experiment's own event file (add_hparams writes its hyper-parameters into a sub-folder's)
    events = min((run_dir / "evaluate").rglob("events.out.tfevents.*"), key=lambda path: len(path.parts))
    accumulator = EventAccumulator(str(events), size_guidance={"images": 0})
    accumulator.Reload()
    (image,) = accumulator.Images("episodes")
    assert (image.height, image.width, image.step) == (80, 96, 0)
    gif = iio.imread(image.encoded_image_string, extension=".gif", index=None)[..., :3]
    durations = [iio.immeta(image.encoded_image_string, extension=".gif", index=i)["duration"] for i in range(len(gif))]
    # Pillow merges a run of identical frames into one that lasts as long: the GIF plays every recorded frame
    assert sum(durations) == evaluation["video_frames"] * 1000 / VIDEO_FPS
    assert gif.shape[1:] == mp4.shape[1:] and len(gif) <= len(mp4)


def test_without_ffmpeg_the_video_is_a_gif_and_without_imageio_none_and_the_results_are_written(tmp_path, monkeypatch):
    run_dir = tmp_path / "run"
    train(config(*SMALL, "algo=ql_lp", "train.episodes=16"), run_dir)
    evaluate = ROOT / "recipes" / "evaluate.py"
    args = [f"run_dir={run_dir}", "episodes=4", "num_envs=2", "video=true", "video_episodes=1"]
    # Each package hidden as an uninstalled one is: its import fails, its module spec is None.
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    result = run_script_in_process(evaluate, *args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    evaluation = json.loads((run_dir / EVALUATION_FILE).read_text())
    assert evaluation["video"] == str(run_dir / "evaluate.gif") and "a GIF, not an MP4" in evaluation["video_note"]
    assert f"video: {run_dir / 'evaluate.gif'} ({evaluation['video_frames']} frames; a GIF, not an MP4" in result.stdout
    assert decoded_video(run_dir / "evaluate.gif").shape[1:] == (80, 96, 3)

    monkeypatch.setitem(sys.modules, "imageio", None)
    (run_dir / EVALUATION_FILE).unlink()
    result = run_script_in_process(evaluate, *args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    evaluation = json.loads((run_dir / EVALUATION_FILE).read_text())
    assert evaluation["video"] is None and evaluation["episodes"] == 4, "the evaluation is written all the same"
    assert "no video written: no video encoder is installed (imageio is missing)" in result.stdout
    assert "pip install 'torchrl-lp[video]'" in evaluation["video_note"]


def test_the_recipes_run_as_modules_and_from_a_config_dir_of_ones_own(tmp_path):
    conf = tmp_path / "my_conf" / "env"
    conf.mkdir(parents=True)
    (conf / "short_cliff.yaml").write_text("defaults:\n  - cliff\n  - _self_\nname: short_cliff\n")
    result = subprocess.run(
        [sys.executable, "-m", "torchrl_lp.recipes.train", "--config-dir", "my_conf", "env=short_cliff", "--help"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "torchrl-lp-train" in result.stdout and "name: short_cliff" in result.stdout


CORRIDOR = textwrap.dedent('''
    """A 5-cell corridor: start in cell 0, action 1 moves right, 0 left; reaching cell 4 succeeds."""
    import torch
    from tensordict import TensorDict
    from torchrl.data import Binary, Bounded, Categorical, Composite
    from torchrl.envs import EnvBase


    class Corridor(EnvBase):
        def __init__(self, num_envs, seed):
            super().__init__(batch_size=torch.Size([num_envs]))
            self.cell = torch.zeros(num_envs, dtype=torch.long)
            flag = Binary(n=1, shape=(num_envs, 1), dtype=torch.bool)
            self.observation_spec = Composite(
                observation=Bounded(0.0, 1.0, shape=(num_envs, 5)), cell=Categorical(5, shape=(num_envs,)),
                success=flag.clone(), shape=(num_envs,))
            self.action_spec = Categorical(2, shape=(num_envs,))
            self.reward_spec = Bounded(0.0, 1.0, shape=(num_envs, 1))
            self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), shape=(num_envs,))

        def _observe(self, success):
            return {
                "observation": torch.nn.functional.one_hot(self.cell, 5).float(),
                "cell": self.cell.clone(),
                "success": success,
            }

        def _reset(self, tensordict, **kwargs):
            reset = None if tensordict is None else tensordict.get("_reset", None)
            self.cell = (
                torch.where(reset.reshape(-1), 0, self.cell) if reset is not None else torch.zeros_like(self.cell)
            )
            done = torch.zeros(*self.batch_size, 1, dtype=torch.bool)
            return TensorDict({**self._observe(done), "done": done, "terminated": done.clone()}, self.batch_size)

        def _step(self, tensordict):
            self.cell = (self.cell + 2 * tensordict["action"] - 1).clamp(0, 4)
            success = (self.cell == 4).unsqueeze(-1)
            return TensorDict(
                {
                    **self._observe(success),
                    "reward": success.float(),
                    "done": success,
                    "terminated": success.clone(),
                },
                self.batch_size,
            )

        def _set_seed(self, seed):
            pass


    def make_env(num_envs, seed):
        return Corridor(num_envs, seed)
''')
CORRIDOR_CONFIG = textwrap.dedent("""
    name: corridor
    kwargs:
      make_env: {_target_: corridor_env.make_env, _partial_: true}
      observation_key: observation
      max_steps: 12
    metric: {_target_: torchrl_lp.transforms.ExactMatch, key: cell}
""")


def test_a_users_own_env_trains_through_the_recipe(tmp_path):
    (tmp_path / "corridor_env.py").write_text(CORRIDOR)
    (tmp_path / "conf" / "env").mkdir(parents=True)
    (tmp_path / "conf" / "env" / "corridor.yaml").write_text(CORRIDOR_CONFIG)
    result = recipe(
        "train.py",
        "--config-dir",
        str(tmp_path / "conf"),
        "env=corridor",
        "algo=ppo_lp",
        *SMALL,
        f"hydra.run.dir={tmp_path / 'run'}",
        cwd=tmp_path,
        env=[str(tmp_path)],
    )
    assert result.returncode == 0, result.stderr[-3000:]
    saved = json.loads((tmp_path / "run" / "results.json").read_text())
    assert saved["env"] == "corridor" and saved["eval_episodes"] == 20 and saved["train_episodes"] == 8
    assert all(row["frames"] <= row["episodes"] * 12 for row in saved["history"]), (
        "the StepCounter(max_steps) limit holds"
    )
    assert 0.0 < saved["history"][0]["loop_rate"] < 1.0, "the loop mask read the user's privileged cell"
