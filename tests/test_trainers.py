"""The LP losses inside TorchRL's own trainers, on the slip cliff-walk.

- ``DQNTrainer`` + ``DQNLPLoss`` (gamma 1) on a Q-table, the loop mask attached by ``LoopMaskTransform`` on the
  trainer's replay buffer (fixed-size collector batches: the transform holds unfinished episodes back);
- ``PPOTrainer`` + ``ClipPPOLPLoss`` on whole-episode batches (``Collector(trajs_per_batch=..., traj_format="cat")``),
  the mask attached by the same transform registered as the trainer's ``batch_process`` hook (before the trainer's GAE).

Masks are checked against a brute-force recomputation on whole episodes, and learning against the exact success rate of
the learned policy (``torchrl_lp.analysis.evaluate_policy``).
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch
from conftest import brute_force_loop_mask
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import HardUpdate
from torchrl.objectives.value import GAE
from torchrl.trainers.algorithms import DQNTrainer, PPOTrainer

from torchrl_lp.analysis import evaluate_policy, greedy_policy
from torchrl_lp.envs import SlipCliffEnv
from torchrl_lp.models import PPOMLPNet, QTable, make_ppo_actor_critic, make_q_value_actor
from torchrl_lp.objectives import ClipPPOLPLoss, DQNLPLoss
from torchrl_lp.transforms import ExactMatch, LoopMaskTransform

torch.set_num_threads(1)

pytestmark = [
    # TorchRL 0.14 trainers register their own 'optimizer' / 'post_loss' hooks, which warn about those stages' future.
    pytest.mark.filterwarnings("ignore::FutureWarning:torchrl"),
    pytest.mark.filterwarnings("ignore:.*experimental/prototype feature:UserWarning"),
]

P_SLIP, MAX_STEPS, N_ACTIONS = 0.1, 30, 4
TRAJ_IDS = ("collector", "traj_ids")
SEED = 0


def episodes_by_trajectory(data: TensorDictBase) -> dict[int, TensorDictBase]:
    """The transitions of each trajectory id, in storage order."""
    traj_ids = data.get(TRAJ_IDS)
    return {int(traj): data[traj_ids == traj] for traj in traj_ids.unique()}


def assert_whole_episode_with_exact_mask(episode: TensorDictBase) -> list[bool]:
    """The trajectory is one complete episode (steps 0..L-1, done only at the end) and its stored loop mask equals the
    brute-force one over the cell index; returns that mask."""
    length = episode.batch_size[0]
    assert episode["step_count"].squeeze(-1).tolist() == list(range(length))
    done = episode["next", "done"].squeeze(-1)
    assert done[-1] and not done[:-1].any()
    expected = brute_force_loop_mask(episode["observation"].tolist(), done.tolist())
    assert episode["loop_mask"].squeeze(-1).tolist() == expected
    return expected


def greedy_success(table: QTable) -> float:
    """Exact success rate of the Q-table's greedy policy on the default cliff."""
    policy = greedy_policy(table.table.detach())
    return evaluate_policy(SlipCliffEnv().layout, policy, p_slip=P_SLIP, max_steps=MAX_STEPS).success_rate


def test_dqn_trainer_trains_ql_lp_with_loop_mask_on_replay_buffer():
    torch.manual_seed(SEED)
    num_envs, frames_per_batch, optim_steps_per_batch = 32, 1024, 30
    total_frames = 8 * frames_per_batch  # greedy success 0.656 already, as after 16 (measured)
    env = SlipCliffEnv(batch_size=[num_envs], p_slip=P_SLIP, max_steps=MAX_STEPS, seed=SEED)
    table = QTable(num_states=env.layout.n_cells, num_actions=N_ACTIONS)
    greedy = make_q_value_actor(table, num_actions=N_ACTIONS)
    explore = EGreedyModule(env.action_spec_unbatched, eps_init=1.0, eps_end=0.3, annealing_num_steps=total_frames // 2)
    # Batches of 32 steps per env: episodes straddle batches, so the buffer's transform must hold tails back.
    collector = Collector(
        env,
        TensorDictSequential(greedy, explore),
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        auto_register_policy_transforms=False,
    )
    loss = DQNLPLoss(greedy, gamma=1.0, loss_function="half_l2", reduction="sum", delay_value=True)
    mask = LoopMaskTransform(ExactMatch("observation"))
    replay_buffer = ReplayBuffer(storage=LazyTensorStorage(2 * total_frames), batch_size=128, transform=mask)
    trainer = DQNTrainer(
        collector=collector,
        total_frames=total_frames,
        frame_skip=1,
        optim_steps_per_batch=optim_steps_per_batch,
        loss_module=loss,
        optimizer=torch.optim.SGD(loss.parameters(), lr=0.03),
        replay_buffer=replay_buffer,
        target_net_updater=HardUpdate(loss, value_network_update_interval=20),
        greedy_module=explore,
        progress_bar=False,
        enable_logging=False,
    )
    sampled = []

    def record_sample(batch: TensorDictBase) -> TensorDictBase:
        sampled.append(batch.select("loop_mask", TRAJ_IDS, "step_count").clone())
        return batch

    trainer.register_op("process_optim_batch", record_sample)  # runs after the trainer's replay-buffer sample
    initial_success = greedy_success(table)
    trainer.train()

    # Every collected transition is stored with its mask or still held back (its episode has not ended).
    assert len(replay_buffer) + mask.pending_transitions == trainer.collected_frames
    assert mask.pending_transitions > 0
    stored = replay_buffer.storage[: len(replay_buffer)]
    expected_mask = {}
    for traj, episode in episodes_by_trajectory(stored).items():
        for step, keep in enumerate(assert_whole_episode_with_exact_mask(episode)):
            expected_mask[traj, step] = keep
    assert 0 < stored["loop_mask"].float().mean() < 1  # exploration made loops, and not only loops

    assert len(sampled) == optim_steps_per_batch * trainer.collected_frames // frames_per_batch
    for batch in sampled:
        assert batch["loop_mask"].dtype == torch.bool and batch["loop_mask"].shape == (128, 1)
        pairs = zip(batch.get(TRAJ_IDS).tolist(), batch["step_count"].squeeze(-1).tolist())
        assert batch["loop_mask"].squeeze(-1).tolist() == [expected_mask[pair] for pair in pairs]

    # A zero Q-table's greedy policy walks up into the top wall (success 0); the trained one reaches the goal. The
    # risky route alone succeeds with 0.9**4 = 0.656, the safe route with 1.
    assert initial_success == 0.0
    assert greedy_success(table) >= 0.6


PPO_EPOCHS, PPO_STEPS_PER_EPOCH = 4, 4  # PPOTrainer's default num_epochs, and optim_steps_per_batch


@dataclass
class PPORun:
    """What a ``train_ppo`` run leaves to check.

    Attributes:
        trainer: the trained ``PPOTrainer``.
        mask: the ``LoopMaskTransform`` registered as its ``batch_process`` hook.
        loss_inputs: every batch the loss read, one per optimisation step.
        initial_success, final_success: exact success rate of the stochastic policy before and after training.
        policy_head_change: the largest absolute change of a policy-head parameter.
    """

    trainer: PPOTrainer
    mask: LoopMaskTransform
    loss_inputs: list[TensorDictBase]
    initial_success: float
    final_success: float
    policy_head_change: float


def ppo_success(actor, env: SlipCliffEnv) -> float:
    """Exact success rate of the stochastic policy (softmax of the actor's logits in every cell)."""
    cells = TensorDict(observation_onehot=torch.eye(env.layout.n_cells), batch_size=[env.layout.n_cells])
    with torch.no_grad():
        probs = actor(cells)["logits"].double().softmax(-1)
    return evaluate_policy(env.layout, probs, p_slip=P_SLIP, max_steps=MAX_STEPS).success_rate


def train_ppo(*, seed: int, total_frames: int, hide_loops: bool = False) -> PPORun:
    """PPO-LP by ``PPOTrainer`` on whole-episode batches; ``hide_loops`` overwrites the mask with all-False by a second
    ``batch_process`` hook. No entropy bonus: the policy head then gets gradient from the clipped objective only."""
    torch.manual_seed(seed)
    env = SlipCliffEnv(batch_size=[16], p_slip=P_SLIP, max_steps=MAX_STEPS, seed=seed)
    net = PPOMLPNet(in_features=env.layout.n_cells, num_actions=N_ACTIONS)
    actor, critic = make_ppo_actor_critic(net, num_actions=N_ACTIONS, in_key="observation_onehot")
    collector = Collector(
        env,
        actor,
        frames_per_batch=128,
        trajs_per_batch=32,
        traj_format="cat",
        total_frames=total_frames,
        auto_register_policy_transforms=False,
    )
    loss = ClipPPOLPLoss(actor, critic, clip_epsilon=0.1, entropy_coeff=0.0, normalize_advantage=True)
    trainer = PPOTrainer(
        collector=collector,
        total_frames=total_frames,
        frame_skip=1,
        num_epochs=PPO_EPOCHS,
        optim_steps_per_batch=PPO_STEPS_PER_EPOCH,
        loss_module=loss,
        gae=GAE(gamma=1.0, lmbda=0.95, value_network=critic),
        optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
        progress_bar=False,
        enable_logging=False,
    )
    mask = LoopMaskTransform(ExactMatch("observation"))
    # batch_process sees each whole-episode batch once, before the trainer's GAE (pre_epoch) and the loss.
    trainer.register_op("batch_process", mask)
    if hide_loops:

        def mask_every_step(batch: TensorDictBase) -> TensorDictBase:
            batch["loop_mask"] = torch.zeros_like(batch["loop_mask"])
            return batch

        trainer.register_op("batch_process", mask_every_step)
    loss_inputs = []

    def record_loss_input(batch: TensorDictBase) -> TensorDictBase:
        keys = ("loop_mask", "advantage", "observation", "step_count", ("next", "done"), TRAJ_IDS)
        loss_inputs.append(batch.select(*keys).clone())
        return batch

    trainer.register_op("process_optim_batch", record_loss_input)  # without a replay buffer: the whole batch
    head_before = [param.detach().clone() for param in net.policy_head.parameters()]
    initial_success = ppo_success(actor, env)
    trainer.train()
    head_after = net.policy_head.parameters()
    head_change = max((after - before).abs().max().item() for after, before in zip(head_after, head_before))
    return PPORun(trainer, mask, loss_inputs, initial_success, ppo_success(actor, env), head_change)


def test_ppo_trainer_trains_ppo_lp_on_whole_episodes_with_exact_masks():
    total_frames = 40 * 128
    run = train_ppo(seed=SEED, total_frames=total_frames)
    updates_per_batch = PPO_EPOCHS * PPO_STEPS_PER_EPOCH
    assert len(run.loss_inputs) % updates_per_batch == 0
    starts = range(0, len(run.loss_inputs), updates_per_batch)
    collected_batches = [run.loss_inputs[start : start + updates_per_batch] for start in starts]
    # Every transition the trainer got was masked once and reached the loss; whole-episode batches hold nothing back.
    assert run.mask.processed_transitions == run.trainer.collected_frames > total_frames // 2
    assert run.mask.pending_transitions == 0
    assert sum(updates[0].numel() for updates in collected_batches) == run.trainer.collected_frames
    for updates in collected_batches:
        batch = updates[0]
        assert all((update.get(TRAJ_IDS) == batch.get(TRAJ_IDS)).all() for update in updates)  # one batch, 16 updates
        assert batch["loop_mask"].dtype == torch.bool and batch["loop_mask"].shape == batch["advantage"].shape
        for episode in episodes_by_trajectory(batch).values():
            assert_whole_episode_with_exact_mask(episode)
    masks = torch.cat([updates[0]["loop_mask"] for updates in collected_batches])
    assert 0 < masks.float().mean() < 1
    # A near-uniform initial policy mostly falls off the cliff; PPO-LP learns to reach the goal.
    assert run.initial_success < 0.1
    assert run.final_success > run.initial_success + 0.2
    assert run.policy_head_change > 0


def test_ppo_trainer_loss_reads_the_mask_all_false_mask_freezes_the_policy_head():
    run = train_ppo(seed=SEED, total_frames=16 * 128, hide_loops=True)
    assert run.loss_inputs
    assert all(not batch["loop_mask"].any() for batch in run.loss_inputs)
    # The advantages are not zero: only the mask zeroes the policy gradient (the shared torso still learns the critic).
    assert all(batch["advantage"].abs().sum() > 0 for batch in run.loss_inputs)
    assert run.policy_head_change == 0.0
