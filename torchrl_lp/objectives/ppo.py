"""PPO-LP (the paper's Eq. 11): TorchRL's clipped PPO with the advantage multiplied by the loop mask."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss

from torchrl_lp.objectives.loop_penalty import LoopMaskKeys, LoopPenaltyLossMixin


class ClipPPOLPLoss(LoopPenaltyLossMixin, ClipPPOLoss):
    """PPO-LP: :class:`~torchrl.objectives.ClipPPOLoss` with ``A_t * phi_t`` in both surrogate terms (Eq. 11).

    The advantage is masked AFTER any normalisation (``normalize_advantage`` / ``advantage_norm``): standardising a
    masked advantage would shift the zeros away from zero and undo the mask, so a step inside a loop contributes no
    policy gradient. The advantage is TorchRL's GAE (computed by the loss when ``"advantage"`` is absent) over the whole
    episodes of the batch; truncated steps bootstrap, as in TorchRL.

    ``mask_value_target`` chooses the critic's regression target:

    - ``False`` (default): the critic learns the unpenalised value ``V^pi`` (GAE's ``value_target``), and only the
      policy gradient is penalised; the critic stays a good baseline for the advantage.
    - ``True``: the critic learns ``value_target * phi_t``, a loop-penalised value (zero inside loops).

    With ``loop_penalty=False`` it is exactly ``ClipPPOLoss`` with the same arguments.

    Args:
        actor_network, critic_network: as in ``ClipPPOLoss``.

    Keyword Args:
        loop_penalty (bool): multiply the advantage by phi (key ``loop_mask``, ``set_keys(loop_mask=...)``). Defaults
            to True; the mask must then be in the input.
        mask_value_target (bool): also multiply the critic's target by phi. Defaults to False.
        **kwargs: passed on to ``ClipPPOLoss`` (``clip_epsilon``, ``entropy_coeff``, ``normalize_advantage``, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_lp.models import PPOMLPNet, make_ppo_actor_critic
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> actor, critic = make_ppo_actor_critic(PPOMLPNet(in_features=2, num_actions=2), num_actions=2,
        ...                                       in_key="observation")
        >>> loss = ClipPPOLPLoss(actor, critic, clip_epsilon=0.1, entropy_coeff=2e-4, normalize_advantage=True)
        >>> data = actor(TensorDict({"observation": torch.randn(4, 2)}, [4])).detach()
        >>> data["advantage"] = torch.tensor([[1.0], [-1.0], [2.0], [0.5]])
        >>> data["value_target"] = torch.zeros(4, 1)
        >>> data["loop_mask"] = torch.tensor([[True], [False], [True], [True]])
        >>> sorted(k for k in loss(data).keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective']
    """

    @dataclass
    class _AcceptedKeys(LoopMaskKeys, ClipPPOLoss._AcceptedKeys):
        """ClipPPO's keys plus ``loop_mask`` (:class:`~torchrl_lp.objectives.loop_penalty.LoopMaskKeys`)."""

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self,
        actor_network=None,
        critic_network=None,
        *,
        loop_penalty: bool = True,
        mask_value_target: bool = False,
        **kwargs,
    ) -> None:
        self.mask_value_target = mask_value_target
        super().__init__(actor_network, critic_network, loop_penalty=loop_penalty, **kwargs)

    # TorchRL has no public hook between normalising the advantage and using it; this private one is guarded by
    # tests/test_objectives.py (test_torchrl_private_hooks_are_unchanged, ..._calls_the_normalisation_hook_once).
    def _maybe_normalize_advantage(
        self, advantage: torch.Tensor, tensordict: TensorDictBase, *args, **kwargs
    ) -> torch.Tensor:
        advantage = super()._maybe_normalize_advantage(advantage, tensordict, *args, **kwargs)
        return self.loop_penalised(advantage, tensordict)

    def loss_critic(self, tensordict: TensorDictBase):
        if self.loop_penalty and self.mask_value_target:
            target = tensordict.get(self.tensor_keys.value_target, None)
            if target is not None:
                tensordict = tensordict.clone(False)
                tensordict.set(self.tensor_keys.value_target, self.loop_penalised(target, tensordict))
        return super().loss_critic(tensordict)
