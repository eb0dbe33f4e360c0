"""Bottle-contents models: VGGish and the Bi-GRU classifier (shapes, logits, padding, training smoke)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from mmnet.data.bottles.features import log_mel_patches
from mmnet.models.sequence_classifier import BiGRUClassifier
from mmnet.models.vggish import VGGish

SMALL = 1 / 16
FREQUENCIES = (1.0, 2.5, 5.0)
"""Toy classes: tone frequencies (kHz for VGGish, cycles per 20 frames for the GRU)."""


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _fit(model: nn.Module, x: torch.Tensor, y: torch.Tensor, steps: int, lr: float) -> None:
    """Adam on random minibatches of 32 with the cross-entropy of the logits."""
    generator = torch.Generator().manual_seed(0)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    for _ in range(steps):
        batch = torch.randint(len(y), (32,), generator=generator)
        loss = nn.functional.cross_entropy(model(x[batch]), y[batch])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()


def _accuracy(model: nn.Module, x: torch.Tensor, y: torch.Tensor) -> float:
    with torch.no_grad():
        return float((model(x).argmax(dim=1) == y).float().mean())


def _tone_patches(n_per_class: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """One 1 s clip per example, a tone of its class's frequency in noise: ``[n, 1, 96, 64]``, ``[n]``."""
    rng = np.random.default_rng(seed)
    t = np.arange(16000) / 16000
    x, y = [], []
    for label, khz in enumerate(FREQUENCIES):
        for _ in range(n_per_class):
            hz = 1000 * khz * rng.uniform(0.95, 1.05)
            clip = rng.uniform(0.1, 0.5) * np.sin(2 * np.pi * hz * t) + 0.05 * rng.standard_normal(t.size)
            x.append(log_mel_patches(clip, 16000))
            y.append(label)
    return torch.from_numpy(np.stack(x)), torch.tensor(y)


def _sinusoid_sequences(n_per_class: int, seed: int, steps: int = 30) -> tuple[torch.Tensor, torch.Tensor]:
    """A sinusoid of random phase over time in every feature, plus noise: ``[n, steps, 21]``, ``[n]``."""
    generator = torch.Generator().manual_seed(seed)
    t = torch.arange(steps, dtype=torch.float32)[None, :, None]
    x, y = [], []
    for label, cycles in enumerate(FREQUENCIES):
        phase = 2 * torch.pi * torch.rand(n_per_class, 1, 1, generator=generator)
        wave = torch.sin(2 * torch.pi * cycles * t / 20 + phase)
        x.append(wave + 0.3 * torch.randn(n_per_class, steps, 21, generator=generator))
        y += [label] * n_per_class
    return torch.cat(x), torch.tensor(y)


def test_vggish_is_the_published_architecture():
    model = VGGish(12)
    convs = [m for m in model.features if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 128, 256, 256, 512, 512]
    assert all(c.kernel_size == (3, 3) for c in convs)
    assert sum(isinstance(m, nn.MaxPool2d) for m in model.features) == 4
    linears = [m for m in model.embedding if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [
        (512 * 6 * 4, 4096),
        (4096, 4096),
        (4096, 128),
    ]
    classifier = sum(p.numel() for p in model.classifier.parameters())
    assert sum(p.numel() for p in model.parameters()) - classifier == 72_141_184  # published VGGish


def test_vggish_shapes_logits_and_padding():
    torch.manual_seed(0)
    model = VGGish(5, width=SMALL).eval()
    x = torch.randn(3, 4, 96, 64)
    assert model.embed(x[0]).shape == (4, 128)
    logits = model(x)
    assert logits.shape == (3, 5)
    assert not torch.allclose(logits.sum(dim=1), torch.ones(3))
    assert (logits < 0).any()
    padded = x.clone()
    padded[0, 2:] = 1e6
    with torch.no_grad():
        torch.testing.assert_close(model(padded, torch.tensor([2, 4, 4]))[0], model(x[:1, :2])[0])
        torch.testing.assert_close(
            model(x[:1, :2])[0], model.classifier(model.embed(x[0, :2]).mean(0).relu())
        )


def test_vggish_trains_on_tone_frequencies():
    torch.manual_seed(0)
    x, y = _tone_patches(16, seed=0)
    x_test, y_test = _tone_patches(10, seed=1)
    model = VGGish(len(FREQUENCIES), width=SMALL)
    _fit(model, x, y, steps=40, lr=1e-3)
    assert _accuracy(model, x_test, y_test) >= 0.8  # chance 1/3


def test_bigru_classifier_shapes_and_logits():
    torch.manual_seed(0)
    model = BiGRUClassifier(12, hidden=8, layers=2).eval()
    assert model.encoder.in_features == 21
    assert model.encoder.out_features == 16
    x = torch.randn(3, 401, 21)
    logits = model(x, torch.tensor([401, 200, 80]))
    assert logits.shape == (3, 12)
    assert not torch.allclose(logits.sum(dim=1), torch.ones(3))
    assert (logits < 0).any()
    with torch.no_grad():
        torch.testing.assert_close(model(x[1:2, :200]), logits[1:2])


def test_bigru_classifier_trains_on_sinusoid_frequencies():
    torch.manual_seed(0)
    x, y = _sinusoid_sequences(32, seed=0)
    x_test, y_test = _sinusoid_sequences(20, seed=1)
    model = BiGRUClassifier(len(FREQUENCIES), hidden=16, layers=1, dropout=0.0)
    _fit(model, x, y, steps=40, lr=1e-2)
    assert _accuracy(model, x_test, y_test) >= 0.8  # chance 1/3


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: VGGish(0), "n_classes"),
        (lambda: VGGish(3, width=0.0), "width"),
        (lambda: VGGish(3, width=SMALL)(torch.randn(2, 96, 64)), "x must"),
        (lambda: VGGish(3, width=SMALL)(torch.zeros(1, 1, 96, 64, dtype=torch.long)), "float"),
        (lambda: VGGish(3, width=SMALL)(torch.randn(2, 3, 96, 64), torch.tensor([1, 4])), "lengths"),
        (lambda: BiGRUClassifier(True), "n_classes"),
        (lambda: BiGRUClassifier(3, hidden=0), "hidden"),
        (lambda: BiGRUClassifier(3)(torch.randn(2, 10, 13)), "x of shape"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
