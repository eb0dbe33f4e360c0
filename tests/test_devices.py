"""The models and heads give the CPU's results on every device present: each test runs on the CPU, and
again on CUDA where a CUDA device exists (on this project's CPU machines the CUDA cases skip)."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from lightning.fabric.utilities.apply_func import move_data_to_device

from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.data.cy101.prepare import prepare_data
from mmnet.models.heads import CTCHead, HMMHead
from mmnet.tasks.categorize.task import CategorizeTask
from mmnet.tasks.folds import model_options
from tests.configs import compose_train
from tests.devices import DEVICES
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides


@pytest.fixture(scope="module")
def fusion(tiny_root, tmp_path_factory):
    cfg = compose_train(
        [*_tiny_overrides(tiny_root, tmp_path_factory.mktemp("devices")), *SMALL_MODEL, "behavior=tap"]
    )
    data = prepare_data(cfg)
    datamodule = ExplorationDataModule(data.features, data.folds[0], batch_size=4)
    datamodule.setup()
    torch.manual_seed(0)
    options = model_options(cfg) | {"modalities": ["vision", "audio", "haptic"]}
    options.pop("schedule")
    return CategorizeTask(datamodule.spec, options).eval(), next(iter(datamodule.test_dataloader()))


@pytest.mark.parametrize("device", DEVICES)
def test_the_fusion_network_and_its_gradients_match_the_cpu(fusion, device):
    task, batch = fusion
    moved = copy.deepcopy(task).to(device)
    logits = {}
    grads = {}
    for name, model, inputs in (("cpu", task, batch), (device, moved, move_data_to_device(batch, device))):
        model.zero_grad()
        out = model(inputs)
        F.cross_entropy(out, inputs["label"]).backward()
        logits[name] = out.detach().cpu()
        grads[name] = [p.grad.detach().cpu() for p in model.parameters() if p.grad is not None]
    torch.testing.assert_close(logits[device], logits["cpu"], rtol=1e-4, atol=1e-4)
    for a, b in zip(grads[device], grads["cpu"], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4)
    probs = moved.probabilities(move_data_to_device(batch, device), [0.5, 1.0])
    assert probs.device.type == torch.device(device).type
    torch.testing.assert_close(probs.cpu(), task.probabilities(batch, [0.5, 1.0]), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("head", ["hmm", "ctc"])
def test_transcript_heads_train_and_decode_alike_on_every_device(device, head):
    torch.manual_seed(0)
    features, lengths = torch.randn(2, 40, 6), torch.tensor([40, 31])
    transcripts = [[0, 1, 2], [2, 0]]
    if head == "hmm":
        cpu = HMMHead(6, 3, 3, transcript_loss="viterbi")
    else:
        cpu = CTCHead(6, 3, alignment="segmental")
    moved = copy.deepcopy(cpu).to(device)
    losses = []
    for model, x in ((cpu, features), (moved, features.to(device))):
        model.train()
        if head == "hmm":
            loss = model.loss(x, lengths.to(x.device), transcripts=transcripts)
        else:
            loss = model.loss(x, lengths.to(x.device), transcripts)
        loss.backward()
        losses.append(loss.detach().cpu())
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(moved.linear.weight.grad.cpu(), cpu.linear.weight.grad, rtol=1e-4, atol=1e-6)
    decoded = moved.eval().decode_segments(features.to(device), lengths.to(device))
    assert decoded.device.type == torch.device(device).type
    assert torch.equal(decoded.cpu(), cpu.eval().decode_segments(features, lengths))
