"""The GRU recurrence with its written backward (`mmnet.models.gru`) against autograd and torch.nn.GRU."""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional as F

import mmnet.models.gru
from mmnet.models.encoders import TTGRU, VisionTTGRU
from mmnet.models.gru import gru_states, gru_step
from tests.devices import DEVICES


def _step_by_step(gates_x, weight, bias):
    h = gates_x.new_zeros(gates_x.shape[0], weight.shape[1])
    states = []
    for t in range(gates_x.shape[1]):
        h = gru_step(gates_x[:, t], F.linear(h, weight, bias), h)[0]
        states.append(h)
    return torch.stack(states, dim=1)


def _inputs(batch=3, steps=7, hidden=5, bias=True, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    gates_x = torch.randn(batch, steps, 3 * hidden, generator=g, dtype=dtype, requires_grad=True)
    weight = (0.5 * torch.randn(3 * hidden, hidden, generator=g, dtype=dtype)).requires_grad_()
    b = torch.randn(3 * hidden, generator=g, dtype=dtype, requires_grad=True) if bias else None
    return gates_x, weight, b


@pytest.mark.parametrize("bias", [True, False])
def test_the_backward_passes_gradcheck(bias):
    gates_x, weight, b = _inputs(bias=bias)
    assert torch.autograd.gradcheck(gru_states, (gates_x, weight, b))


def test_gradients_equal_torch_grus_on_every_state():
    """The peer: torch.nn.GRU with the same maps; the input map is a dense layer here."""
    torch.manual_seed(1)
    inputs, hidden = 4, 6
    peer = torch.nn.GRU(inputs, hidden, batch_first=True).double()
    x = torch.randn(2, 9, inputs, dtype=torch.float64)
    upstream = torch.randn(2, 9, hidden, dtype=torch.float64)
    (peer(x)[0] * upstream).sum().backward()
    gates_x = F.linear(x, peer.weight_ih_l0, peer.bias_ih_l0)
    ours = gru_states(gates_x, peer.weight_hh_l0, peer.bias_hh_l0)
    params = [peer.weight_ih_l0, peer.bias_ih_l0, peer.weight_hh_l0, peer.bias_hh_l0]
    grads = torch.autograd.grad((ours * upstream).sum(), params)
    for p, grad in zip(params, grads, strict=True):
        torch.testing.assert_close(grad, p.grad, rtol=0, atol=1e-12)


def test_states_are_bit_for_bit_the_step_by_step_ones_with_and_without_gradients():
    gates_x, weight, b = _inputs(batch=5, steps=11, hidden=16, dtype=torch.float32)
    expected = _step_by_step(gates_x.detach(), weight.detach(), b.detach())
    assert torch.equal(gru_states(gates_x, weight, b), expected)
    with torch.no_grad():
        assert torch.equal(gru_states(gates_x, weight, b), expected)


def test_float32_gradients_agree_with_autograd_of_the_steps():
    gates_x, weight, b = _inputs(batch=5, steps=61, hidden=32, dtype=torch.float32)
    upstream = torch.randn(5, 61, 32)
    expected = torch.autograd.grad((_step_by_step(gates_x, weight, b) * upstream).sum(), (gates_x, weight, b))
    got = torch.autograd.grad((gru_states(gates_x, weight, b) * upstream).sum(), (gates_x, weight, b))
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=1e-4, atol=1e-5)


def test_the_ttgru_trains_through_the_written_backward_and_infers_step_by_step(monkeypatch):
    gru = TTGRU([4, 6], [2, 2], [1, 2, 1])
    x = torch.randn(2, 5, 24)
    assert type(gru.sequence(x).grad_fn).__name__ == "_RecurrenceBackward"

    def refuse(*args):
        raise AssertionError("the written backward ran without gradients")

    monkeypatch.setattr(mmnet.models.gru._Recurrence, "apply", refuse)
    with torch.no_grad():
        gru(x)


@pytest.mark.parametrize("device", DEVICES)
def test_under_bfloat16_autocast_the_written_backwards_give_float32s_gradients_to_its_rounding(device):
    """Autograd runs a Function's backward outside autocast; both written backwards (the recurrence's
    and the TT map's first two cores', `mmnet.models.autocast`) run under the forward's state, so
    bfloat16 activations meet float32 weights, on the CPU as under `trainer=gpu`'s bf16-mixed on CUDA.
    bfloat16 keeps 8 bits of mantissa: over these few layers each gradient stays within 5% (relative
    norm) of float32's."""
    torch.manual_seed(0)
    vision = VisionTTGRU(frame_shape=(3, 12, 10), in_factors=[2, 3, 4, 15], hidden_factors=[2, 2, 2, 2])
    vision = vision.to(device)
    frames = torch.randint(0, 256, (2, 5, 3, 12, 10), dtype=torch.uint8).to(device)
    vision(frames).sum().backward()
    expected = {name: p.grad.clone() for name, p in vision.named_parameters()}
    vision.zero_grad(set_to_none=True)
    with torch.autocast(device, dtype=torch.bfloat16):
        states = vision.sequence(frames)
    assert type(states.grad_fn).__name__ == "_RecurrenceBackward"
    states[:, -1].float().sum().backward()
    for name, p in vision.named_parameters():
        assert p.grad.dtype == torch.float32, name
        assert (p.grad - expected[name]).norm() <= 0.05 * expected[name].norm(), name
