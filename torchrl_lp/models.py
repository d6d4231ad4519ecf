"""The paper's models (Appendix A.3, Fig. 7) and factories that wrap them into TorchRL actors.

- :class:`QTable`: the grid-world's tabular Q model over an int64 cell index.
- :class:`MCConvQNet`: Fig. 7 right, the MC (and QL) Q-network on 3x64x64 images.
- :class:`PPOConvNet`: Fig. 7 left, three conv blocks and two FC-150 heads (policy logits, state value). The figure's
  text is partly illegible; we read it as Conv 4x4 (16, 32, 64 channels, stride 1) + ReLU + max-pool 2 per block.
- :class:`MLPQNet` / :class:`PPOMLPNet`: the same heads on state vectors.

Image inputs are channels-first ``[*batch, C, H, W]``, uint8 (scaled to [0, 1]) or float; any leading batch dims work.
Flattened sizes come from a dry run at construction, so other image sizes work through ``image_size``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torch.distributions import Categorical as CategoricalDistribution
from torchrl.data import Categorical, OneHot
from torchrl.modules import MLP, ActorValueOperator, ProbabilisticActor, QValueActor, ValueOperator
from torchrl.modules.distributions import OneHotCategorical
from torchrl.modules.tensordict_module import SafeProbabilisticTensorDictSequential

IMAGE_SHAPE_ERR = "{name} expects images [*batch, {channels}, H, W], got shape {shape}."
ACTION_SPACE_ERR = "action_space must be 'categorical' or 'one_hot', got {action_space!r}."


class QTable(nn.Module):
    """A Q-table ``[num_states, num_actions]`` indexed by an int64 cell index.

    Keyword Args:
        num_states (int): number of cells.
        num_actions (int): number of actions.
        init_value (float): initial Q value of every entry. Defaults to 0.0.
        observation_has_feature_dim (bool): the observation is ``[*batch, 1]`` rather than ``[*batch]``. Defaults to
            False.

    Examples:
        >>> table = QTable(num_states=3, num_actions=2)
        >>> table(torch.tensor([0, 2])).shape
        torch.Size([2, 2])
    """

    SIZE_ERR = "QTable: num_states and num_actions must be positive, got {num_states} and {num_actions}."
    OBS_DTYPE_ERR = "QTable needs an integer cell-index observation, got dtype {dtype}."
    OBS_RANGE_ERR = "QTable observation indices must lie in [0, {num_states}), got values from {low} to {high}."

    def __init__(
        self, *, num_states: int, num_actions: int, init_value: float = 0.0, observation_has_feature_dim: bool = False
    ) -> None:
        super().__init__()
        if num_states < 1 or num_actions < 1:
            raise ValueError(self.SIZE_ERR.format(num_states=num_states, num_actions=num_actions))
        self.num_states = num_states
        self.observation_has_feature_dim = observation_has_feature_dim
        self.table = nn.Parameter(torch.full((num_states, num_actions), float(init_value)))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if observation.is_floating_point() or observation.dtype == torch.bool:
            raise TypeError(self.OBS_DTYPE_ERR.format(dtype=observation.dtype))
        if self.observation_has_feature_dim:
            observation = observation.squeeze(-1)
        if observation.numel() and (observation.min() < 0 or observation.max() >= self.num_states):
            raise ValueError(
                self.OBS_RANGE_ERR.format(
                    num_states=self.num_states, low=observation.min().item(), high=observation.max().item()
                )
            )
        return self.table[observation]


def _as_float_images(images: torch.Tensor, channels: int, name: str) -> tuple[torch.Tensor, torch.Size]:
    """Returns ``images`` as float ``[N, C, H, W]`` in [0, 1] for uint8 input, plus the leading batch shape."""
    if images.ndim < 3 or images.shape[-3] != channels:
        raise ValueError(IMAGE_SHAPE_ERR.format(name=name, channels=channels, shape=tuple(images.shape)))
    batch_shape = images.shape[:-3]
    images = images.reshape(-1, *images.shape[-3:])
    if images.dtype == torch.uint8:
        return images.float().div(255.0), batch_shape
    return images.float(), batch_shape


class _ChannelsLastMaxPool2x2(torch.autograd.Function):
    """``max_pool2d(x, 2)`` of a channels-first ``[N, C, H, W]`` tensor through PyTorch's channels-last CPU kernel,
    which is vectorised (the channels-first one is scalar, ~3x slower here); the backward is PyTorch's own, on the
    channels-first tensors and the same indices, so the gradient is the one ``nn.MaxPool2d`` gives, bit for bit."""

    @staticmethod
    def forward(ctx, images: torch.Tensor) -> torch.Tensor:
        pooled, indices = torch.ops.aten.max_pool2d_with_indices(
            images.contiguous(memory_format=torch.channels_last), [2, 2], [2, 2]
        )
        indices = indices.contiguous()  # the same index of each window's first maximum, in each channel's plane
        ctx.save_for_backward(images, indices)
        return pooled.contiguous()

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        images, indices = ctx.saved_tensors
        return torch.ops.aten.max_pool2d_with_indices_backward(
            grad.contiguous(), images, [2, 2], [2, 2], [0, 0], [1, 1], False, indices
        )


class MaxPool2x2(nn.MaxPool2d):
    """``nn.MaxPool2d(2)`` with the same outputs and gradients, bit for bit, computed faster on the CPU.

    PyTorch's CPU kernel for channels-first images is scalar: in the PPO conv net's updates it took a third as long as
    the convolutions, forward and backward together (measured). Without a gradient, each output is the maximum of its
    window's four strided views (``torch.maximum`` selects, so the values are exact, ~9x faster); with one,
    :class:`_ChannelsLastMaxPool2x2`. Other inputs (not 4-D, not on the CPU) take ``nn.MaxPool2d``'s own path.

    Examples:
        >>> images = torch.randn(2, 3, 7, 7)
        >>> torch.equal(MaxPool2x2()(images), nn.MaxPool2d(2)(images))
        True
    """

    def __init__(self) -> None:
        super().__init__(kernel_size=2)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.device.type != "cpu":
            return super().forward(images)
        if torch.is_grad_enabled() and images.requires_grad:
            return _ChannelsLastMaxPool2x2.apply(images)
        height, width = images.shape[-2] // 2 * 2, images.shape[-1] // 2 * 2  # floor mode: an odd last row/column drops
        corners = [images[..., i:height:2, j:width:2] for i in (0, 1) for j in (0, 1)]
        return torch.maximum(torch.maximum(corners[0], corners[1]), torch.maximum(corners[2], corners[3]))


def _flat_size(torso: nn.Module, channels: int, image_size: Sequence[int]) -> int:
    with torch.no_grad():
        return torso(torch.zeros(1, channels, *image_size)).shape[-1]


class MCConvQNet(nn.Module):
    """Fig. 7 right: Conv 5x5/2 -> 64 + ReLU + max-pool 2, Conv 4x4/2 -> 128 + ReLU + max-pool 2, FC 512, FC 256, FC A.

    Keyword Args:
        num_actions (int): number of actions (output width).
        in_channels (int): image channels. Defaults to 3.
        image_size (tuple[int, int]): (H, W) used to size the first FC layer. Defaults to (64, 64) (flat size 1152).

    Examples:
        >>> net = MCConvQNet(num_actions=3)
        >>> net(torch.zeros(2, 3, 64, 64, dtype=torch.uint8)).shape
        torch.Size([2, 3])
    """

    def __init__(self, *, num_actions: int, in_channels: int = 3, image_size: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.torso = nn.Sequential(
            nn.Conv2d(in_channels, 64, kernel_size=5, stride=2),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Conv2d(64, 128, kernel_size=4, stride=2),
            nn.ReLU(),
            nn.MaxPool2d(2),
            nn.Flatten(),
        )
        flat = _flat_size(self.torso, in_channels, image_size)
        self.head = nn.Sequential(
            nn.Linear(flat, 512), nn.ReLU(), nn.Linear(512, 256), nn.ReLU(), nn.Linear(256, num_actions)
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        flat, batch_shape = _as_float_images(images, self.in_channels, type(self).__name__)
        return self.head(self.torso(flat)).reshape(*batch_shape, -1)


class MLPQNet(nn.Module):
    """An MLP Q-network on state vectors: ``in_features`` -> hidden ReLU layers -> ``num_actions``.

    Keyword Args:
        in_features (int): observation size.
        num_actions (int): number of actions.
        hidden (Sequence[int]): hidden widths. Defaults to (512, 256), Fig. 7's FC sizes.

    Examples:
        >>> MLPQNet(in_features=4, num_actions=2)(torch.zeros(5, 4)).shape
        torch.Size([5, 2])
    """

    def __init__(self, *, in_features: int, num_actions: int, hidden: Sequence[int] = (512, 256)) -> None:
        super().__init__()
        self.mlp = MLP(in_features=in_features, out_features=num_actions, num_cells=list(hidden))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.mlp(observation.float())


class PPOConvNet(nn.Module):
    """Fig. 7 left: three Conv 4x4 + ReLU + max-pool 2 blocks, then an FC-150 policy head and an FC-150 value head.

    The torso is shared by both heads (:func:`make_ppo_actor_critic` wires it once). ``forward`` returns
    ``(logits, state_value)``.

    Keyword Args:
        num_actions (int): number of actions.
        in_channels (int): image channels. Defaults to 3.
        channels (Sequence[int]): the three conv widths. Defaults to (16, 32, 64).
        image_size (tuple[int, int]): (H, W) used to size the heads. Defaults to (64, 64).

    Examples:
        >>> logits, value = PPOConvNet(num_actions=3)(torch.zeros(2, 3, 64, 64))
        >>> logits.shape, value.shape
        (torch.Size([2, 3]), torch.Size([2, 1]))
    """

    def __init__(
        self,
        *,
        num_actions: int,
        in_channels: int = 3,
        channels: Sequence[int] = (16, 32, 64),
        image_size: Sequence[int] = (64, 64),
    ) -> None:
        super().__init__()
        self.in_channels = in_channels
        layers: list[nn.Module] = []
        for c_in, c_out in zip((in_channels, *channels[:-1]), channels):
            layers += [nn.Conv2d(c_in, c_out, kernel_size=4), nn.ReLU(), MaxPool2x2()]
        self.conv = nn.Sequential(*layers, nn.Flatten())
        flat = _flat_size(self.conv, in_channels, image_size)
        self.policy_head = nn.Sequential(nn.Linear(flat, 150), nn.ReLU(), nn.Linear(150, num_actions))
        self.value_head = nn.Sequential(nn.Linear(flat, 150), nn.ReLU(), nn.Linear(150, 1))

    #: Images per forward without a gradient: their activations then stay in the CPU caches, which made a pass over ~50
    #: images 1.0-1.9x faster on CPU (measured), with the same values
    #: (each image's forward is its own: the tests check it).
    NO_GRAD_CHUNK = 16

    def torso(self, images: torch.Tensor) -> torch.Tensor:
        flat, batch_shape = _as_float_images(images, self.in_channels, type(self).__name__)
        if torch.is_grad_enabled() or flat.shape[0] <= self.NO_GRAD_CHUNK:
            hidden = self.conv(flat)
        else:  # a backward would sum the chunks' gradients in another order: only gradient-free passes are chunked
            hidden = torch.cat([self.conv(chunk) for chunk in flat.split(self.NO_GRAD_CHUNK)])
        return hidden.reshape(*batch_shape, -1)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = self.torso(images)
        return self.policy_head(hidden), self.value_head(hidden)


class PPOMLPNet(nn.Module):
    """The PPO network for state vectors: an MLP torso and FC-150 policy and value heads.

    Keyword Args:
        in_features (int): observation size.
        num_actions (int): number of actions.
        hidden (Sequence[int]): torso widths. Defaults to (64, 64).

    Examples:
        >>> logits, value = PPOMLPNet(in_features=4, num_actions=2)(torch.zeros(5, 4))
        >>> logits.shape, value.shape
        (torch.Size([5, 2]), torch.Size([5, 1]))
    """

    def __init__(self, *, in_features: int, num_actions: int, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.mlp = MLP(
            in_features=in_features, out_features=hidden[-1], num_cells=list(hidden[:-1]), activate_last_layer=True
        )
        self.policy_head = nn.Sequential(nn.Linear(hidden[-1], 150), nn.ReLU(), nn.Linear(150, num_actions))
        self.value_head = nn.Sequential(nn.Linear(hidden[-1], 150), nn.ReLU(), nn.Linear(150, 1))

    def torso(self, observation: torch.Tensor) -> torch.Tensor:
        return self.mlp(observation.float())

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = self.torso(observation)
        return self.policy_head(hidden), self.value_head(hidden)


class _DirectWrite:
    """Writes a module's plain-tensor outputs straight into the tensordict.

    tensordict 0.14's ``TensorDictModule`` passes every output through ``TensorDict.from_any``, which (for a tensor,
    returned unchanged) first looks pandas up with ``importlib.util.find_spec``: a file-system search on every call
    where pandas is not installed, ~0.1 ms per module output and so per env step. Anything but plain tensors takes
    the library's own path.
    """

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        if tensordict_out is not None or self.inplace is not True or not all(type(t) is torch.Tensor for t in tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        out_keys = self.out_keys_source if out_keys is None else out_keys
        if len(out_keys) != len(tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)  # raises its error
        for key, tensor in zip(out_keys, tensors):
            if key != "_":
                tensordict.set(key, tensor)
        return tensordict


class DirectTensorDictModule(_DirectWrite, TensorDictModule):
    """A :class:`~tensordict.nn.TensorDictModule` without tensordict 0.14's per-output ``from_any`` cost (same
    results; see ``_DirectWrite``).

    Examples:
        >>> from tensordict import TensorDict
        >>> module = DirectTensorDictModule(nn.Linear(2, 1), in_keys=["x"], out_keys=["y"])
        >>> module(TensorDict({"x": torch.zeros(3, 2)}, [3]))["y"].shape
        torch.Size([3, 1])
    """


class _DirectValueOperator(_DirectWrite, ValueOperator):
    """TorchRL's ``ValueOperator`` without the per-output ``from_any`` cost."""


class _Torso(nn.Module):
    """Exposes a PPO net's ``torso`` method as a module, so that a ``TensorDictModule`` can call it."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.net.torso(observation)


def _action_spec(num_actions: int, action_space: str):
    if action_space == "categorical":
        return Categorical(num_actions)
    if action_space == "one_hot":
        return OneHot(num_actions)
    raise ValueError(ACTION_SPACE_ERR.format(action_space=action_space))


def make_q_value_actor(
    q_network: nn.Module, *, num_actions: int, in_key: NestedKey = "observation", action_space: str = "categorical"
) -> QValueActor:
    """Wraps a Q module (``QTable``, ``MCConvQNet``, ``MLPQNet``) into a greedy TorchRL :class:`QValueActor`.

    The actor writes ``"action_value"``, ``"chosen_action_value"`` and ``"action"`` (an int64 index for
    ``action_space="categorical"``, a one-hot vector for ``"one_hot"``).

    Examples:
        >>> from tensordict import TensorDict
        >>> actor = make_q_value_actor(QTable(num_states=3, num_actions=2), num_actions=2)
        >>> actor(TensorDict({"observation": torch.tensor([1])}, [1]))["action"]
        tensor([0])
    """
    spec = _action_spec(num_actions, action_space)
    module = DirectTensorDictModule(q_network, in_keys=[in_key], out_keys=["action_value"])
    return QValueActor(module, spec=spec, action_space=action_space)


def make_ppo_actor_critic(
    net: nn.Module, *, num_actions: int, in_key: NestedKey = "pixels", action_space: str = "categorical"
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Builds a TorchRL categorical policy and a ``ValueOperator`` sharing ``net``'s torso
    (``PPOConvNet``/``PPOMLPNet``).

    Returns:
        ``(actor, critic)``: the actor writes ``"logits"``, ``"action"`` and ``"action_log_prob"``; the critic writes
        ``"state_value"``. Both read the torso output ``"hidden"`` computed from ``in_key``.

    Examples:
        >>> from tensordict import TensorDict
        >>> actor, critic = make_ppo_actor_critic(PPOMLPNet(in_features=4, num_actions=2), num_actions=2,
        ...                                       in_key="observation")
        >>> td = critic(actor(TensorDict({"observation": torch.zeros(3, 4)}, [3])))
        >>> td["action"].shape, td["state_value"].shape
        (torch.Size([3]), torch.Size([3, 1]))
    """
    spec = _action_spec(num_actions, action_space)
    distribution = CategoricalDistribution if action_space == "categorical" else OneHotCategorical
    operator = ActorValueOperator(
        DirectTensorDictModule(_Torso(net), in_keys=[in_key], out_keys=["hidden"]),
        ProbabilisticActor(
            DirectTensorDictModule(net.policy_head, in_keys=["hidden"], out_keys=["logits"]),
            in_keys=["logits"],
            spec=spec,
            distribution_class=distribution,
            return_log_prob=True,
        ),
        _DirectValueOperator(net.value_head, in_keys=["hidden"]),
    )
    return operator.get_policy_operator(), operator.get_value_operator()


def split_ppo_actor_critic(
    actor: ProbabilisticActor, critic: ValueOperator
) -> tuple[TensorDictModule, SafeProbabilisticTensorDictSequential, ValueOperator]:
    """The shared torso and the two heads of a :func:`make_ppo_actor_critic` pair (the same modules, not copies).

    A loss built on the heads reads the torso output ``"hidden"``: compute it once per minibatch with the torso, and
    the policy and value terms share that one forward (and backward) pass, where ``ClipPPOLoss`` on the full pair runs
    the torso twice.

    Examples:
        >>> from tensordict import TensorDict
        >>> actor, critic = make_ppo_actor_critic(PPOMLPNet(in_features=4, num_actions=2), num_actions=2,
        ...                                       in_key="observation")
        >>> torso, actor_head, critic_head = split_ppo_actor_critic(actor, critic)
        >>> td = critic_head(torso(TensorDict({"observation": torch.zeros(3, 4)}, [3])))
        >>> torch.equal(td["state_value"], critic(TensorDict({"observation": torch.zeros(3, 4)}, [3]))["state_value"])
        True
    """
    torso, *head = actor.module
    return torso, SafeProbabilisticTensorDictSequential(*head), critic.module[1]
