"""Predictions over interaction time: the truncations stacked into one pass give what one pass per
truncation gives, whatever the chunking; and bfloat16 autocast keeps the float32 predictions."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from lightning.fabric.utilities.apply_func import move_data_to_device

from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.data.cy101.prepare import prepare_data
from mmnet.tasks.categorize.task import CategorizeTask, truncate
from mmnet.tasks.folds import model_options
from tests.configs import compose_train
from tests.devices import DEVICES
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

FRACTIONS = [float(f) for f in np.linspace(0.1, 1.0, 10)]


@pytest.fixture(scope="module")
def fusion_batch(tiny_root, tmp_path_factory):
    cache = tmp_path_factory.mktemp("over_time_cache")
    cfg = compose_train([*_tiny_overrides(tiny_root, cache), *SMALL_MODEL, "behavior=tap", "cv.folds=[0]"])
    data = prepare_data(cfg)
    datamodule = ExplorationDataModule(data.features, data.folds[0], batch_size=4)
    datamodule.setup()
    torch.manual_seed(0)
    options = model_options(cfg) | {"modalities": ["vision", "audio", "haptic"]}
    options.pop("schedule")
    task = CategorizeTask(datamodule.spec, options).eval()
    return task, next(iter(datamodule.test_dataloader()))


def test_one_stacked_pass_gives_one_pass_per_truncation(fusion_batch):
    task, batch = fusion_batch
    with torch.no_grad():
        one_by_one = torch.stack([F.softmax(task(truncate(batch, f)), dim=-1) for f in FRACTIONS], dim=1)
    rows = len(batch["label"])
    assert one_by_one.shape == (rows, len(FRACTIONS), len(task.classes))
    for max_rows in (None, 1, rows, 3 * rows, 1000):  # one fraction per pass, exact chunks, all at once
        stacked = task.probabilities(batch, FRACTIONS, max_rows=max_rows)
        torch.testing.assert_close(stacked, one_by_one, atol=1e-6, rtol=1e-5)
    assert not torch.allclose(one_by_one[:, 0], one_by_one[:, -1])  # the truncations differ


@pytest.mark.parametrize("modality", ["vision", "audio", "haptic"])
def test_one_pass_per_truncation_runs_the_encoder_once_for_every_cut(fusion_batch, modality):
    task, batch = fusion_batch
    encoder = task.model.encoders[modality]
    outside, cuts, inside = [], [], []  # forward's calls from the task itself, truncated's calls
    forward, truncated = encoder.forward, encoder.truncated

    def counted_truncated(x, keeps):
        cuts.append(keeps)
        inside.append(True)
        try:
            return truncated(x, keeps)
        finally:
            inside.pop()

    encoder.forward = lambda x: (None if inside else outside.append(x)) or forward(x)
    encoder.truncated = counted_truncated
    try:
        task.probabilities(batch, FRACTIONS)
    finally:
        del encoder.forward, encoder.truncated
    assert not outside and len(cuts) == 1 and len(cuts[0]) == len(FRACTIONS)


@pytest.mark.parametrize("device", DEVICES)
def test_bfloat16_autocast_keeps_the_float32_predictions(fusion_batch, device):
    """Tolerance: bfloat16 keeps 8 bits of mantissa, a relative error of 2**-8 per operation; over the
    network's few layers the probabilities of this fixed batch move by at most 0.01, and no prediction
    whose top two probabilities are more than 0.1 apart changes. The network is first fitted to the
    batch so that its predictions are confident, not the near-uniform ones of its initialisation. On
    CUDA this is `trainer=gpu`'s bf16-mixed."""
    task, batch = fusion_batch
    task = copy.deepcopy(task).to(device).train()
    batch = move_data_to_device(batch, device)
    optimizer = torch.optim.Adam(task.parameters(), lr=1e-2)
    for _ in range(30):
        optimizer.zero_grad()
        F.cross_entropy(task(batch), batch["label"]).backward()
        optimizer.step()
    task.eval()
    with torch.no_grad():
        full = F.softmax(task(batch), dim=-1)
        with torch.autocast(device, dtype=torch.bfloat16):
            half = F.softmax(task(batch).float(), dim=-1)
    assert full.max() > 0.6, "the fitted network must be confident for this check to mean anything"
    assert (full - half).abs().max() <= 0.01
    top2 = full.topk(2, dim=-1).values
    clear = (top2[:, 0] - top2[:, 1]) > 0.1
    assert clear.any() and torch.equal(full.argmax(-1)[clear], half.argmax(-1)[clear])
