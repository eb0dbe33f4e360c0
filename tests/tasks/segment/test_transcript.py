"""Transcript-supervised heads on tiny synthetic cereal recordings: the loss is finite and falls over a few
updates, training reads no boundary (moving every boundary of the training labels changes nothing), and
the transcript-supervised options resolve and are checked."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mmnet.config  # noqa: F401
from mmnet.data.cereal.datamodule import CerealDataModule
from mmnet.data.cereal.prepare import prepare_cereal
from mmnet.models.heads import transcript_from_frames
from mmnet.models.heads.segmental import runs
from mmnet.tasks.folds import model_options
from mmnet.tasks.segment.job import view_spec
from mmnet.tasks.segment.task import SegmentTask, resolved
from tests.configs import compose_train, on_existing_data

SMALL = [
    "model.encoder.hidden=16",
    "model.encoder.layers=2",
    "model.encoder.dropout=0.0",
    "model.frame_stride=8",
]
HEADS = {
    "hmm": ["model=hmm_neural", "model.supervision=transcript"],
    "ctc": ["model=ctc"],
}


@pytest.fixture(scope="module")
def cereal(cereal_runs_root, tmp_path_factory):
    cache = tmp_path_factory.mktemp("transcript_cache")
    cfg = compose_train([*on_existing_data("segment", cereal_runs_root, cache), "cv.k=3", "cv.folds=[0]"])
    return prepare_cereal(cfg), cache


def _setup(cereal_runs_root, cereal, head: str, extra: list[str] = ()):
    data, cache = cereal
    cfg = compose_train(
        [*on_existing_data("segment", cereal_runs_root, cache), "cv.k=3", *HEADS[head], *SMALL, *extra]
    )
    datamodule = CerealDataModule(
        data.recordings, data.folds[0], view_spec(cfg), data.classes, frame_stride=cfg.model.frame_stride
    )
    datamodule.setup()
    batch = next(iter(datamodule.loader("train", shuffle=False)))
    return cfg, datamodule, batch


def _moved_boundaries(labels: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """The same transcripts with every boundary moved: each run gives its neighbour a third of itself."""
    out = labels.clone()
    for b, n in enumerate(lengths.tolist()):
        start, pieces = 0, runs(labels[b, :n].numpy())
        for i, (_, size) in enumerate(pieces[:-1]):
            out[b, start + size - size // 3 : start + size] = pieces[i + 1][0]
            start += size
    return out


def _train(cfg, datamodule, batch, steps: int) -> tuple[list[float], SegmentTask]:
    torch.manual_seed(0)
    task = SegmentTask(datamodule.spec, model_options(cfg), lr=3e-3)
    optimizer = torch.optim.Adam(task.parameters(), lr=3e-3)
    losses = []
    for _ in range(steps):
        loss = task.loss(batch, task.encode(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    return losses, task


@pytest.mark.parametrize("head", sorted(HEADS))
def test_transcript_training_loss_is_finite_falls_and_reads_no_boundary(cereal_runs_root, cereal, head):
    cfg, datamodule, batch = _setup(cereal_runs_root, cereal, head, ["model.warmup_epochs=0"])
    losses, task = _train(cfg, datamodule, batch, steps=12)
    assert np.isfinite(losses).all() and np.mean(losses[-3:]) < np.mean(losses[:3]), losses
    moved = dict(batch, labels=_moved_boundaries(batch["labels"], batch["lengths"]))
    assert not torch.equal(moved["labels"], batch["labels"])
    for b, n in enumerate(batch["lengths"].tolist()):
        same = transcript_from_frames(batch["labels"][b, :n])
        assert transcript_from_frames(moved["labels"][b, :n]) == same
    moved_losses, moved_task = _train(cfg, datamodule, moved, steps=12)
    assert moved_losses == losses
    for a, b in zip(task.state_dict().values(), moved_task.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    task.eval()
    decoded = task.decode(batch)
    assert decoded.shape == batch["labels"].shape and int(decoded[batch["labels"] >= 0].min()) >= 0


def test_transcript_options_resolve_to_segmental_grammar_decoding_and_are_checked(cereal_runs_root, cereal):
    cfg, datamodule, _ = _setup(cereal_runs_root, cereal, "hmm")
    options = resolved(model_options(cfg))
    chosen = (options["decoder"], options["grammar"], options["transcript_loss"])
    assert chosen == ("segmental", True, "viterbi")
    assert SegmentTask(datamodule.spec, model_options(cfg)).monitor == "val_transcript_edit"
    frames = resolved(model_options(compose_train(["task=segment", "model=hmm_neural"])))
    assert (frames["decoder"], frames["grammar"]) == ("frames", False)
    forward = resolved(
        model_options(_setup(cereal_runs_root, cereal, "hmm", ["model.transcript_loss=forward"])[0])
    )
    assert (forward["decoder"], forward["grammar"]) == ("frames", False), (
        "the soft chain likelihood, as before"
    )
    for extra, message in (
        (["model.decoder=segmental", "model.supervision=frames"], "length model"),
        (["model.transcript_loss=forward", "model.decoder=segmental"], "length model"),
        (["model.transcript_loss=soft"], "transcript_loss"),
    ):
        cfg, datamodule, _ = _setup(cereal_runs_root, cereal, "hmm", extra)
        with pytest.raises(ValueError, match=message):
            SegmentTask(datamodule.spec, model_options(cfg))
