"""The PPO conv net's fast paths give its plain computation bit for bit: ``MaxPool2x2`` against ``nn.MaxPool2d(2)``
(outputs and gradients, alone and in the net), the chunked gradient-free torso against one pass and image by image."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_lp.models import MaxPool2x2, PPOConvNet

torch.set_num_threads(1)


def _inputs(kind: str, shape, generator) -> torch.Tensor:
    values = torch.randn(shape, generator=generator)
    if kind == "relu":  # the zeros of a ReLU: ties in almost every window, where the first maximum takes the gradient
        return values.relu()
    if kind == "ties":  # few distinct values, so ties between positive maxima too
        return torch.randint(-1, 3, shape, generator=generator).float()
    return values


@pytest.mark.parametrize("kind", ["normal", "relu", "ties"])
@pytest.mark.parametrize("shape", [(32, 16, 61, 61), (4, 32, 27, 27), (1, 64, 10, 10), (3, 2, 7, 6)])
def test_max_pool_2x2_equals_pytorch_bit_for_bit(kind, shape):
    generator = torch.Generator().manual_seed(sum(shape))
    images = _inputs(kind, shape, generator)
    grad = torch.randn((shape[0], shape[1], shape[2] // 2, shape[3] // 2), generator=generator)
    with torch.no_grad():
        assert torch.equal(MaxPool2x2()(images), nn.MaxPool2d(2)(images))
    ours, reference = images.clone().requires_grad_(), images.clone().requires_grad_()
    pooled, expected = MaxPool2x2()(ours), nn.MaxPool2d(2)(reference)
    assert torch.equal(pooled, expected) and pooled.is_contiguous()
    pooled.backward(grad)
    expected.backward(grad)
    assert torch.equal(ours.grad, reference.grad)
    assert ours.grad.stride() == reference.grad.stride()


def _with_torch_pooling(net: PPOConvNet) -> nn.Sequential:
    """The same weights and layers, with ``nn.MaxPool2d(2)`` for each ``MaxPool2x2``."""
    return nn.Sequential(*(nn.MaxPool2d(2) if isinstance(layer, MaxPool2x2) else layer for layer in net.conv))


def test_ppo_torso_equals_torch_pooling_in_values_and_gradients():
    torch.manual_seed(0)
    net = PPOConvNet(num_actions=7)
    images = torch.rand(12, 3, 64, 64)
    hidden = net.torso(images)
    reference_torso = _with_torch_pooling(net)
    assert sum(isinstance(layer, MaxPool2x2) for layer in net.conv) == 3
    assert not any(isinstance(layer, MaxPool2x2) for layer in reference_torso)
    expected = reference_torso(images)
    assert torch.equal(hidden, expected)
    grad = torch.randn_like(hidden)
    ours = torch.autograd.grad(hidden, list(net.conv.parameters()), grad)
    reference = torch.autograd.grad(expected, list(net.conv.parameters()), grad)
    assert all(torch.equal(a, b) for a, b in zip(ours, reference))


def test_ppo_net_keeps_its_parameter_names():
    """Checkpoints written with ``nn.MaxPool2d`` load unchanged: the convs keep their places in ``conv``."""
    names = [name for name, _ in PPOConvNet(num_actions=7).conv.named_parameters()]
    assert names == ["0.weight", "0.bias", "3.weight", "3.bias", "6.weight", "6.bias"]


def test_ppo_torso_without_gradient_is_chunked_with_the_same_values():
    """A gradient-free torso pass over more than ``NO_GRAD_CHUNK`` images runs in chunks: it must give what one pass
    gives, image for image (each image's forward is its own), and what the gradient-enabled pass gives."""
    torch.manual_seed(0)
    net = PPOConvNet(num_actions=7)
    images = torch.rand(2 * PPOConvNet.NO_GRAD_CHUNK + 7, 3, 64, 64)
    first_conv_batches = []
    net.conv[0].register_forward_hook(lambda module, args, out: first_conv_batches.append(len(out)))
    with torch.no_grad():
        chunked = net.torso(images)
        assert first_conv_batches == [PPOConvNet.NO_GRAD_CHUNK, PPOConvNet.NO_GRAD_CHUNK, 7]
        whole = net.conv(images)
        singles = torch.cat([net.conv(image[None]) for image in images])
    assert torch.equal(chunked, whole) and torch.equal(chunked, singles)
    assert torch.equal(chunked, net.torso(images).detach())
