"""The tasks' Adam: fused where it can be, the same update as the per-parameter loop, frozen weights out."""

from __future__ import annotations

import copy

import torch

from mmnet.tasks.base import adam


def test_fused_adam_makes_the_loops_update_and_leaves_frozen_parameters_out():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(30, 40), torch.nn.ReLU(), torch.nn.Linear(40, 5))
    loop_net, initial = copy.deepcopy(net), copy.deepcopy(net)
    fused = adam(net.parameters(), lr=1e-2, weight_decay=1e-3)
    loop = torch.optim.Adam(loop_net.parameters(), lr=1e-2, weight_decay=1e-3)
    assert fused.defaults["fused"] and not loop.defaults["fused"]
    x, y = torch.randn(16, 30), torch.randint(0, 5, (16,))
    for _ in range(50):
        for model, optimizer in ((net, fused), (loop_net, loop)):
            optimizer.zero_grad()
            torch.nn.functional.cross_entropy(model(x), y).backward()
            optimizer.step()
    for a, b in zip(net.parameters(), loop_net.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(net[0].weight, initial[0].weight, atol=1e-3)  # both trained, alike
    net[0].requires_grad_(False)
    trained = {id(p) for group in adam(net.parameters(), 1e-3, 0.0).param_groups for p in group["params"]}
    assert trained == {id(net[2].weight), id(net[2].bias)}
