"""torchrl-lp against Stable-Baselines3 at equal frame budgets: frames/s and final success rate, measured in this run.

Two tasks, each trained three times from the same initial weights under the same seed, one run after the other:
``SB3 <algo>``, ``torchrl-lp <algo> (no LP)`` and ``torchrl-lp <algo>-LP``.

1. DQN on ``torchrl_lp/SlipCliff-v0`` (the slip cliff-walk, reward 1 only at the goal, 30-step limit), gamma 1, a
   constant epsilon of 0.3. Both libraries see only the env's ``observation`` entry (a ``Discrete`` cell index), one-hot
   encoded (SB3 by its own preprocessing, torchrl-lp by a one-hot layer in front of
   :class:`~torchrl_lp.models.MLPQNet`), into the same MLP (Linear-Tanh-Linear-Tanh-Linear: the torchrl ``MLP``'s
   default activation, passed to SB3 as ``activation_fn``). Score: the EXACT success rate of each run's greedy policy
   (``Q`` computed for every cell with the run's own network, :func:`~torchrl_lp.analysis.greedy_policy` and
   :func:`~torchrl_lp.analysis.evaluate_policy`). LP: ``LoopMaskTransform(ExactMatch("observation"))`` on the replay
   buffer, :class:`~torchrl_lp.objectives.DQNLPLoss`.
2. PPO on ``torchrl_lp/JacoGrasp-v0`` (PyBullet Jaco arm, 30-step limit) from the 64x64 camera image (default) or the
   7-vector state (``--grasp-obs state``), training from random starts, with the hyper-parameters of
   ``recipes/conf/env_algo/grasp_ppo.yaml``. Network: the paper's :class:`~torchrl_lp.models.PPOConvNet` (or
   :class:`~torchrl_lp.models.PPOMLPNet` in state mode); SB3 gets its torso as ``features_extractor_class`` and its two
   FC-150 ReLU heads as ``net_arch=dict(pi=[150], vf=[150])``, ``activation_fn=nn.ReLU``, loaded with the same weights.
   Score: ``--eval-episodes`` greedy episodes (argmax action) from the fixed start, with a Wilson 95 % interval.
   LP: ``LoopMaskTransform(GridCell("ee_pose", 0.1, origin=[0.40, -0.25, 0.18]))`` on each collected batch (it holds an
   unfinished episode's tail back to the next batch), :class:`~torchrl_lp.objectives.ClipPPOLPLoss` with
   ``mask_value_target=True`` (the ``grasp_ppo_lp`` recipe).

The torchrl-lp side is a short training loop of TorchRL pieces (``Collector``, ``ReplayBuffer``, the LP losses,
``LoopMaskTransform``), written to follow SB3's algorithm step for step (see "Same algorithm" below), not the hydra
recipe. Wall seconds count the training call only (SB3's ``learn``, the torchrl loop): not model construction, not
evaluation. Frames/s ratios are against the SB3 run of the same task in this run. The runs are sequential on a shared
machine, so machine load can differ between them: the load average is printed at start and end.

Same algorithm, step for step:

- DQN: the first ``learning_starts`` frames act uniformly at random (SB3's warm-up; the collector's
  ``init_random_frames``), then epsilon-greedy; one Adam step of Huber loss (``smooth_l1``, mean) on a uniform
  with-replacement sample every ``train_freq`` frames once more than ``learning_starts`` frames are in; gradient norm
  clipped; a hard target copy every ``target_update_interval`` frames (counted from the first frame, as SB3 does);
  truncated transitions bootstrap. LP only: transitions reach the buffer when their episode ends (their mask needs the
  whole episode), not on every step.
- PPO: ``n_steps`` frames per rollout (episodes cut at the rollout's end bootstrap from the value of the next state);
  GAE once per rollout; ``n_epochs`` passes over shuffled minibatches of ``batch_size`` (the last one smaller); loss =
  clipped surrogate + ``vf_coef`` * MSE(value, GAE target) - ``ent_coef`` * entropy; gradient norm clipped; Adam.
  LP only: the transitions of the episode still running at a rollout's end are trained on in the next rollout, with
  their recorded (older) log-probabilities and values. As SB3, GAE takes the values from the rollout (the policy writes
  them; :func:`~torchrl_lp.training.algorithms.write_gae` runs the critic only on the next state where a rollout or
  episode ends), and the loss runs the shared torso once per minibatch (``split_ppo_actor_critic``: the heads' loss on
  the torso's output), as ``PPOLearner`` does.

Run: ``python benchmarks/bench_vs_sb3.py [--quick] [--seed 0] [--cliff-frames 20000] [--grasp-frames 3072]
[--grasp-obs pixels|state] [--eval-episodes 20] [--tasks cliff grasp]``. The last line printed is
``min_ratio_vs_sb3=<the smallest torchrl-lp / SB3 frames/s ratio of the run>``. Needs Stable-Baselines3
(``pip install 'torchrl-lp[bench]'``). At the defaults it took 4 minutes on the project's 2-core CPU machine under
load (cliff ~1.5 min, grasp ~2.5 min). The default grasp budget (3072 frames, at least 102 episodes per run) measures
speed: the ``grasp_ppo`` recipe trains for 3000 episodes (~28 min of torchrl-lp training by its own note), so
success rates at this budget say little about either library or about LP.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import random
import sys
import time
import warnings
from dataclasses import asdict, dataclass

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
warnings.filterwarnings("ignore", category=DeprecationWarning)
warnings.filterwarnings("ignore", category=FutureWarning)
warnings.filterwarnings("ignore", message=".*experimental/prototype feature", category=UserWarning)
# The DQN loop copies the target network itself, on SB3's frame schedule (TorchRL's HardUpdate counts optimiser steps).
warnings.filterwarnings("ignore", message="No target network updater has been associated", category=UserWarning)

try:
    import stable_baselines3
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
except ImportError:  # pragma: no cover - depends on the optional extra
    sys.exit("benchmarks/bench_vs_sb3.py needs Stable-Baselines3: pip install 'torchrl-lp[bench]'")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict.nn import TensorDictSequential  # noqa: E402
from torch import nn  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyTensorStorage, ReplayBuffer  # noqa: E402
from torchrl.envs import GymEnv  # noqa: E402
from torchrl.modules import EGreedyModule  # noqa: E402
from torchrl.objectives.value import GAE  # noqa: E402

import torchrl_lp.envs  # noqa: E402,F401  (registers the gymnasium ids)
from torchrl_lp.analysis import evaluate_policy, greedy_policy  # noqa: E402
from torchrl_lp.envs.grasp import ACTION_NAMES, make_grasp_env  # noqa: E402
from torchrl_lp.evaluation import evaluate_success, wilson_interval  # noqa: E402
from torchrl_lp.mdp.cliff_layout import DEFAULT_LAYOUT, N_ACTIONS  # noqa: E402
from torchrl_lp.models import (  # noqa: E402
    MLPQNet,
    PPOConvNet,
    PPOMLPNet,
    make_ppo_actor_critic,
    make_q_value_actor,
    split_ppo_actor_critic,
)
from torchrl_lp.objectives import ClipPPOLPLoss, DQNLPLoss  # noqa: E402
from torchrl_lp.training.algorithms import write_gae  # noqa: E402
from torchrl_lp.transforms import ExactMatch, GridCell, LoopMaskTransform  # noqa: E402

CLIFF_ID, GRASP_ID = "torchrl_lp/SlipCliff-v0", "torchrl_lp/JacoGrasp-v0"
P_SLIP, MAX_STEPS = 0.1, 30  # both envs' defaults (the cliff's p_slip, both step limits)
# --quick: budgets small enough for a check of the whole script in under 2 minutes on a quiet 2-core machine (the
# frames/s figures are noisier than at the defaults).
QUICK = {"cliff_frames": 4_000, "grasp_frames": 512, "eval_episodes": 4}
GRASP_METRIC = dict(key="ee_pose", cell_size=0.1, origin=[0.40, -0.25, 0.18])  # recipes/conf/env/grasp.yaml


# ---------------------------------------------------------------------------------------------- shared hyper-parameters
@dataclass(frozen=True)
class DQNConfig:
    """DQN on the cliff; each field is passed to both libraries."""

    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 1e-3
    gamma: float = 1.0
    batch_size: int = 64
    buffer_size: int = 50_000
    learning_starts: int = 1_000
    train_freq: int = 4  # frames between gradient steps
    gradient_steps: int = 1
    target_update_interval: int = 500  # frames
    epsilon: float = 0.3  # constant (the paper's QL); SB3: exploration_initial_eps = exploration_final_eps
    max_grad_norm: float = 10.0
    adam_eps: float = 1e-5  # SB3's policies' default

    INTERVAL_ERR = (
        "target_update_interval must be a multiple of train_freq (both count frames), got {interval} and {train_freq}."
    )

    def __post_init__(self) -> None:
        if self.target_update_interval % self.train_freq:
            raise ValueError(self.INTERVAL_ERR.format(interval=self.target_update_interval, train_freq=self.train_freq))


@dataclass(frozen=True)
class PPOConfig:
    """PPO on the grasp env (recipes/conf/algo/ppo.yaml + env_algo/grasp_ppo.yaml); each field goes to both
    libraries."""

    learning_rate: float = 1e-4
    gamma: float = 1.0
    gae_lambda: float = 0.95
    n_steps: int = 128  # frames per rollout: ~4 episodes of the grasp recipe's 4-episode batches
    batch_size: int = 32
    n_epochs: int = 4
    clip_range: float = 0.1
    ent_coef: float = 2e-4
    vf_coef: float = 0.5  # x MSE; equals the recipe's smooth_l1 x 1.0 while |error| < 1 (gamma-1 {0, 1} returns)
    normalize_advantage: bool = False
    max_grad_norm: float = 10.0
    adam_eps: float = 1e-5


@dataclass
class RunResult:
    name: str
    frames: int
    seconds: float
    update_seconds: float  # SB3: inside train(); torchrl-lp: everything after the collector yields a batch
    success: float
    detail: str = ""

    @property
    def fps(self) -> float:
        return self.frames / self.seconds


def time_sb3_updates(model) -> list[float]:
    """Wraps ``model.train`` (SB3's gradient phase) to add its seconds to the returned one-element list."""
    spent, train = [0.0], model.train

    def timed_train(*args, **kwargs):
        start = time.perf_counter()
        try:
            return train(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - start

    model.train = timed_train
    return spent


def gradient_step(
    optimizer: torch.optim.Optimizer, loss_module: nn.Module, value: torch.Tensor, max_grad_norm: float
) -> None:
    """One clipped Adam step, as SB3 takes it."""
    optimizer.zero_grad()
    value.backward()
    nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
    optimizer.step()


def seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class PolicyObservation(gym.ObservationWrapper):
    """Exposes only the policy's entry of the project's Dict observation to SB3 (the privileged ``position`` /
    ``ee_pose``, ``success`` and ``risk_area`` entries must not reach SB3's ``MultiInputPolicy``)."""

    def __init__(self, env: gym.Env, key: str):
        super().__init__(env)
        self.key = key
        self.observation_space = env.observation_space[key]

    def observation(self, observation):
        return observation[self.key]


# -------------------------------------------------------------------------------------------------------- DQN, cliff
class OneHotCells(nn.Module):
    """int64 cell index -> float one-hot, what SB3's ``preprocess_obs`` does for a ``Discrete`` observation."""

    def __init__(self, n_cells: int):
        super().__init__()
        self.n_cells = n_cells

    def forward(self, cell: torch.Tensor) -> torch.Tensor:
        return nn.functional.one_hot(cell.long(), self.n_cells).float()


def cliff_q_network(n_cells: int, cfg: DQNConfig) -> nn.Sequential:
    return nn.Sequential(OneHotCells(n_cells), MLPQNet(in_features=n_cells, num_actions=N_ACTIONS, hidden=cfg.hidden))


def mlp_linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def copy_linears(source: nn.Module, target: nn.Module) -> None:
    """Loads the Linear layers of ``source`` into those of ``target``, in order (same shapes required)."""
    pairs = list(zip(mlp_linears(source), mlp_linears(target), strict=True))
    with torch.no_grad():
        for src, dst in pairs:
            dst.weight.copy_(src.weight)
            dst.bias.copy_(src.bias)


def exact_cliff_success(q_values: torch.Tensor) -> float:
    """Exact success rate of the greedy policy of ``q_values`` ``[n_cells, 4]`` on the default cliff."""
    return evaluate_policy(
        DEFAULT_LAYOUT, greedy_policy(q_values.detach().double()), p_slip=P_SLIP, max_steps=MAX_STEPS
    ).success_rate


def sb3_dqn(cfg: DQNConfig, frames: int, seed: int, init: nn.Module) -> RunResult:
    seed_all(seed)
    env = PolicyObservation(gym.make(CLIFF_ID, p_slip=P_SLIP, max_steps=MAX_STEPS), "observation")
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=1.0,
        gamma=cfg.gamma,
        train_freq=cfg.train_freq,
        gradient_steps=cfg.gradient_steps,
        target_update_interval=cfg.target_update_interval,
        exploration_initial_eps=cfg.epsilon,
        exploration_final_eps=cfg.epsilon,
        max_grad_norm=cfg.max_grad_norm,
        policy_kwargs=dict(net_arch=list(cfg.hidden), activation_fn=nn.Tanh, optimizer_kwargs=dict(eps=cfg.adam_eps)),
        seed=seed,
        device="cpu",
    )
    copy_linears(init, model.q_net)
    copy_linears(init, model.q_net_target)
    cells = torch.arange(env.observation_space.n)
    with torch.no_grad():
        assert torch.equal(model.q_net(cells), init(cells)), "SB3's Q-network does not reproduce torchrl-lp's"
    update_seconds = time_sb3_updates(model)
    start = time.perf_counter()
    model.learn(total_timesteps=frames, progress_bar=False)
    seconds = time.perf_counter() - start
    with torch.no_grad():
        success = exact_cliff_success(model.q_net(cells))
    env.close()
    return RunResult("SB3 DQN", model.num_timesteps, seconds, update_seconds[0], success)


def torchrl_dqn(cfg: DQNConfig, frames: int, seed: int, init: nn.Module, *, loop_penalty: bool) -> RunResult:
    seed_all(seed)
    env = GymEnv(CLIFF_ID, categorical_action_encoding=True, p_slip=P_SLIP, max_steps=MAX_STEPS)
    env.set_seed(seed)
    q_net = copy.deepcopy(init)
    greedy = make_q_value_actor(q_net, num_actions=N_ACTIONS, in_key="observation")
    explore = EGreedyModule(env.action_spec, eps_init=cfg.epsilon, eps_end=cfg.epsilon, annealing_num_steps=1)
    loss = DQNLPLoss(greedy, loop_penalty=loop_penalty, gamma=cfg.gamma, loss_function="smooth_l1", delay_value=True)
    optimizer = torch.optim.Adam(loss.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
    mask = LoopMaskTransform(ExactMatch("observation")) if loop_penalty else None
    buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=cfg.batch_size, transform=mask)
    collector = Collector(
        env,
        TensorDictSequential(greedy, explore),
        frames_per_batch=cfg.train_freq,
        total_frames=frames,
        init_random_frames=cfg.learning_starts,
    )

    start = time.perf_counter()
    seen, update_seconds = 0, 0.0
    for batch in collector:
        update_start = time.perf_counter()
        buffer.extend(batch)
        seen += batch.numel()
        if seen % cfg.target_update_interval == 0:  # hard copy every N frames from the first one, before that
            # frame's gradient step (SB3's schedule; TorchRL's HardUpdate would count optimiser steps instead)
            loss.target_value_network_params.data.copy_(loss.value_network_params.data)
        if seen > cfg.learning_starts and len(buffer) > 0:
            for _ in range(cfg.gradient_steps):
                gradient_step(optimizer, loss, loss(buffer.sample())["loss"], cfg.max_grad_norm)
        update_seconds += time.perf_counter() - update_start
    seconds = time.perf_counter() - start
    collector.shutdown()
    with torch.no_grad():
        success = exact_cliff_success(q_net(torch.arange(env.observation_spec["observation"].space.n)))
    detail = f"loop rate {mask.loop_rate:.2f}, {mask.pending_transitions} held back at the end" if mask else ""
    name = "torchrl-lp DQN-LP" if loop_penalty else "torchrl-lp DQN (no LP)"
    return RunResult(name, seen, seconds, update_seconds, success, detail)


# ---------------------------------------------------------------------------------------------------------- PPO, grasp
class ProjectTorso(BaseFeaturesExtractor):
    """SB3 features extractor = the torso of a torchrl-lp PPO net (``PPOConvNet.torso`` / ``PPOMLPNet.torso``).

    SB3 feeds it channels-first float images already divided by 255, which ``PPOConvNet`` takes as they are; the
    heads are SB3's own (``net_arch``), loaded with the net's head weights by :func:`load_heads_into_sb3`.
    """

    def __init__(self, observation_space: gym.Space, net: nn.Module):
        net = copy.deepcopy(net)
        net.policy_head = net.value_head = None  # the heads live in SB3's mlp_extractor / action_net / value_net
        with torch.no_grad():
            features = net.torso(torch.zeros(1, *observation_space.shape)).shape[-1]
        super().__init__(observation_space, features)
        self.net = net

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.net.torso(observations)


def load_heads_into_sb3(net: nn.Module, policy) -> None:
    """Copies ``net``'s FC-150 heads into SB3's (hidden layer: ``mlp_extractor``; output:
    ``action_net``/``value_net``)."""
    copy_linears(net.policy_head[0], policy.mlp_extractor.policy_net)
    copy_linears(net.policy_head[2], policy.action_net)
    copy_linears(net.value_head[0], policy.mlp_extractor.value_net)
    copy_linears(net.value_head[2], policy.value_net)


def grasp_ppo_net(obs_mode: str) -> nn.Module:
    if obs_mode == "pixels":
        return PPOConvNet(num_actions=len(ACTION_NAMES))
    return PPOMLPNet(in_features=7, num_actions=len(ACTION_NAMES))


def obs_key(obs_mode: str) -> str:
    return "pixels" if obs_mode == "pixels" else "observation"


def grasp_gym_env(obs_mode: str, start: str) -> gym.Env:
    return PolicyObservation(gym.make(GRASP_ID, obs_mode=obs_mode, start=start, max_steps=MAX_STEPS), obs_key(obs_mode))


def sb3_ppo(cfg: PPOConfig, frames: int, seed: int, init: nn.Module, obs_mode: str, eval_episodes: int) -> RunResult:
    seed_all(seed)
    env = grasp_gym_env(obs_mode, "random")
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=cfg.learning_rate,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        n_epochs=cfg.n_epochs,
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_range,
        clip_range_vf=None,
        normalize_advantage=cfg.normalize_advantage,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm,
        seed=seed,
        device="cpu",
        policy_kwargs=dict(
            features_extractor_class=ProjectTorso,
            features_extractor_kwargs=dict(net=init),
            net_arch=dict(pi=[150], vf=[150]),
            activation_fn=nn.ReLU,
            ortho_init=False,
            share_features_extractor=True,
            optimizer_kwargs=dict(eps=cfg.adam_eps),
        ),
    )
    load_heads_into_sb3(init, model.policy)
    check_same_ppo_outputs(model.policy, init, model.observation_space)
    update_seconds = time_sb3_updates(model)
    start = time.perf_counter()
    model.learn(total_timesteps=frames, progress_bar=False)
    seconds = time.perf_counter() - start
    env.close()

    eval_env = grasp_gym_env(obs_mode, "fixed")
    successes = 0
    for episode in range(eval_episodes):
        observation, _ = eval_env.reset(seed=seed + 1 if episode == 0 else None)
        done = False
        while not done:
            action, _ = model.predict(observation, deterministic=True)
            observation, reward, terminated, truncated, _ = eval_env.step(int(action))
            done = terminated or truncated
        successes += int(reward > 0)
    eval_env.close()
    return grasp_result("SB3 PPO", model.num_timesteps, seconds, update_seconds[0], successes, eval_episodes)


def check_same_ppo_outputs(policy, net: nn.Module, observation_space: gym.Space) -> None:
    """SB3's policy gives the project net's logits and value on a random observation (same weights, same wiring)."""
    if len(observation_space.shape) == 3:  # SB3's (transposed) image space: uint8 [C, H, W]
        obs = torch.randint(0, 256, (2, *observation_space.shape), dtype=torch.uint8)
        ours = obs.float() / 255.0
    else:
        obs = torch.randn(2, *observation_space.shape)
        ours = obs
    with torch.no_grad():
        features = policy.extract_features(obs.float() if obs.dtype != torch.uint8 else obs)
        latent_pi, latent_vf = policy.mlp_extractor(features)
        logits, value = net(ours)
        diff = max(
            (policy.action_net(latent_pi) - logits).abs().max().item(),
            (policy.value_net(latent_vf) - value).abs().max().item(),
        )
    assert diff < 1e-5, f"SB3's PPO policy does not reproduce torchrl-lp's network (max |diff| {diff:.2e})"


def grasp_result(
    name: str, frames: int, seconds: float, update_seconds: float, successes: int, episodes: int, detail: str = ""
) -> RunResult:
    low, high = wilson_interval(successes, episodes)
    text = f"{successes}/{episodes} from the fixed start, Wilson 95 % [{low:.2f}, {high:.2f}]"
    return RunResult(
        name, frames, seconds, update_seconds, successes / episodes, f"{text}{'; ' + detail if detail else ''}"
    )


def torchrl_ppo(
    cfg: PPOConfig, frames: int, seed: int, init: nn.Module, obs_mode: str, eval_episodes: int, *, loop_penalty: bool
) -> RunResult:
    seed_all(seed)
    env = make_grasp_env(
        seed=seed, categorical_action_encoding=True, obs_mode=obs_mode, start="random", max_steps=MAX_STEPS
    )
    net = copy.deepcopy(init)
    actor, critic = make_ppo_actor_critic(net, num_actions=len(ACTION_NAMES), in_key=obs_key(obs_mode))
    torso, actor_head, critic_head = split_ppo_actor_critic(actor, critic)  # PPOLearner's wiring: one torso pass
    loss = ClipPPOLPLoss(
        actor_head,
        critic_head,
        loop_penalty=loop_penalty,
        mask_value_target=loop_penalty,
        clip_epsilon=cfg.clip_range,
        entropy_coeff=cfg.ent_coef,
        critic_coeff=cfg.vf_coef,
        loss_critic_type="l2",
        normalize_advantage=cfg.normalize_advantage,
    )
    estimator = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=None)
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
    mask = LoopMaskTransform(GridCell(**GRASP_METRIC)) if loop_penalty else None
    # The rollout writes the values too (SB3's rollout buffer keeps them), for GAE.
    collector = Collector(
        env, TensorDictSequential(actor, critic_head), frames_per_batch=cfg.n_steps, total_frames=frames
    )

    start = time.perf_counter()
    seen, update_seconds = 0, 0.0
    for batch in collector:
        update_start = time.perf_counter()
        seen += batch.numel()
        if mask is not None:
            batch = mask(batch)  # whole episodes only: a running episode's tail waits for the next rollout
            if batch.numel() == 0:
                continue
        write_gae(
            batch, critic, estimator, in_key=obs_key(obs_mode), value=batch.get("state_value")
        )  # once per rollout, as SB3
        for _ in range(cfg.n_epochs):
            for index in torch.randperm(batch.numel()).split(cfg.batch_size):
                parts = loss(torso(batch[index]))
                gradient_step(
                    optimizer,
                    net,
                    parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"],
                    cfg.max_grad_norm,
                )
        update_seconds += time.perf_counter() - update_start
    seconds = time.perf_counter() - start
    collector.shutdown()
    env.close()

    eval_env = make_grasp_env(
        seed=seed + 1, categorical_action_encoding=True, obs_mode=obs_mode, start="fixed", max_steps=MAX_STEPS
    )
    result = evaluate_success(eval_env, actor, episodes=eval_episodes, max_steps=MAX_STEPS)
    eval_env.close()
    detail = f"loop rate {mask.loop_rate:.2f}, {mask.pending_transitions} held back at the end" if mask else ""
    name = "torchrl-lp PPO-LP" if loop_penalty else "torchrl-lp PPO (no LP)"
    return grasp_result(name, seen, seconds, update_seconds, result.successes, result.episodes, detail)


# -------------------------------------------------------------------------------------------------------------- report
def print_config(title: str, cfg) -> None:
    print(f"  shared hyper-parameters ({title}), passed to both libraries:")
    for key, value in asdict(cfg).items():
        print(f"    {key:<24} {value}")


def print_rows(rows: list[RunResult], success_label: str) -> None:
    base = rows[0].fps
    print(f"  {'run':<24} {'frames':>7} {'wall s':>7} {'(update)':>8} {'frames/s':>9} {'vs SB3':>7}  {success_label}")
    for row in rows:
        tail = f"  ({row.detail})" if row.detail else ""
        print(
            f"  {row.name:<24} {row.frames:>7d} {row.seconds:>7.1f} {row.update_seconds:>8.1f} {row.fps:>9.1f} "
            f"{row.fps / base:>6.2f}x  {row.success:.3f}{tail}"
        )
    print(
        "  (wall s: the training call; (update): its gradient phase: SB3's train(), torchrl-lp's work after each "
        "collected batch: buffer/mask, GAE, gradient steps; the rest is collection)"
    )


def bench_cliff(frames: int, seed: int) -> list[RunResult]:
    cfg = DQNConfig()
    frames = math.ceil(frames / cfg.train_freq) * cfg.train_freq
    print(f"== DQN on {CLIFF_ID} (p_slip {P_SLIP}, {MAX_STEPS} steps), {frames} frames per run, seed {seed} ==")
    print_config("DQN", cfg)
    seed_all(seed)
    n_cells = gym.make(CLIFF_ID).observation_space["observation"].n
    init = cliff_q_network(n_cells, cfg)  # every run starts from these weights
    print(f"  network: one-hot({n_cells}) -> MLP {list(cfg.hidden)} Tanh -> {N_ACTIONS} Q-values, same initial weights")
    rows = [sb3_dqn(cfg, frames, seed, init)]
    rows.append(torchrl_dqn(cfg, frames, seed, init, loop_penalty=False))
    rows.append(torchrl_dqn(cfg, frames, seed, init, loop_penalty=True))
    print_rows(rows, "exact greedy success (optimum 1.000; the risky route alone 0.656)")
    return rows


def bench_grasp(frames: int, seed: int, obs_mode: str, eval_episodes: int) -> list[RunResult]:
    cfg = PPOConfig()
    frames = math.ceil(frames / cfg.n_steps) * cfg.n_steps
    print(
        f"== PPO on {GRASP_ID} (obs_mode {obs_mode}, training from random starts), {frames} frames per run, "
        f"seed {seed} =="
    )
    print_config("PPO", cfg)
    seed_all(seed)
    init = grasp_ppo_net(obs_mode)
    torso = "PPOConvNet torso (3x conv4x4 + max-pool)" if obs_mode == "pixels" else "PPOMLPNet torso (MLP 64-64)"
    print(f"  network: {torso} -> FC-150 ReLU policy and value heads, shared torso, same initial weights")
    rows = [sb3_ppo(cfg, frames, seed, init, obs_mode, eval_episodes)]
    rows.append(torchrl_ppo(cfg, frames, seed, init, obs_mode, eval_episodes, loop_penalty=False))
    rows.append(torchrl_ppo(cfg, frames, seed, init, obs_mode, eval_episodes, loop_penalty=True))
    print_rows(rows, f"greedy success over {eval_episodes} episodes")
    return rows


def ratios_vs_sb3(rows: list[RunResult]) -> list[float]:
    """Each torchrl-lp run's frames/s over the SB3 run of its task (``rows[0]``)."""
    return [row.fps / rows[0].fps for row in rows[1:]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of every run (and of the shared initial weights)")
    parser.add_argument("--cliff-frames", type=int, default=20_000, help="DQN frames per run on the cliff")
    parser.add_argument(
        "--grasp-frames",
        type=int,
        default=3072,
        help="PPO frames per run on the grasp env (rounded up to a multiple of n_steps)",
    )
    parser.add_argument(
        "--grasp-obs",
        choices=("pixels", "state"),
        default="pixels",
        help="the grasp policy's input: the 64x64 camera image (the paper's) or the 7-vector state",
    )
    parser.add_argument("--eval-episodes", type=int, default=20, help="greedy evaluation episodes per grasp run")
    parser.add_argument("--tasks", nargs="+", choices=("cliff", "grasp"), default=["cliff", "grasp"])
    parser.add_argument("--quick", action="store_true", help=f"a check that runs in under 2 minutes: {QUICK}")
    args = parser.parse_args()
    if args.quick:
        for name, value in QUICK.items():
            setattr(args, name, value)
    torch.set_num_threads(1)
    started = time.perf_counter()
    print(f"stable-baselines3 {stable_baselines3.__version__}, torch {torch.__version__}, torch threads 1")
    print(
        f"load average at start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())} on "
        f"{os.cpu_count()} cores"
    )
    ratios = []
    if "cliff" in args.tasks:
        ratios += ratios_vs_sb3(bench_cliff(args.cliff_frames, args.seed))
    if "grasp" in args.tasks:
        ratios += ratios_vs_sb3(bench_grasp(args.grasp_frames, args.seed, args.grasp_obs, args.eval_episodes))
    print(
        f"load average at end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}; total "
        f"{time.perf_counter() - started:.0f} s"
    )
    print(f"min_ratio_vs_sb3={min(ratios):.3f}")


if __name__ == "__main__":
    main()
