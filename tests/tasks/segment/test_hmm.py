"""The classical recogniser on tiny synthetic cereal data: per-class HMMs, isolated and continuous decoding,
the grammar, the saved models, and the classes it cannot train."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import mmnet.config  # noqa: F401
from mmnet.data.cereal.prepare import PreparedCereal, prepare_cereal
from mmnet.data.cereal.views import FrameScalers, ViewSpec
from mmnet.tasks.segment import hmm
from mmnet.tasks.segment.grammar import cereal_grammar
from tests.configs import compose_train, on_existing_data

AUDIO = ViewSpec(("audio",), audio_coefficients=5, pose="d", pair_specific=True)


@pytest.fixture(scope="module")
def cfg(cereal_runs_root, tmp_path_factory):
    return compose_train(
        [
            *on_existing_data("segment", cereal_runs_root, tmp_path_factory.mktemp("cereal_cache")),
            "cv.k=3",
            "cv.folds=[0]",
            "model.modalities=[audio]",
            "model.fusion=early",
            "model.hmm.iterations=2",
        ]
    )


@pytest.fixture(scope="module")
def data(cfg) -> PreparedCereal:
    return prepare_cereal(cfg)


def _split(data: PreparedCereal, name: str) -> list:
    return [data.recordings[i] for i in getattr(data.folds[0], name)]


@pytest.fixture(scope="module")
def trained(cfg, data) -> hmm.LabelHMMs:
    train = _split(data, "train")
    return hmm.LabelHMMs.fit(train, AUDIO, FrameScalers.fit(train), cfg.model.hmm, data.classes, seed=0)


def _accepted(labels: np.ndarray, classes: tuple[str, ...]) -> bool:
    """Whether the runs of ``labels`` (frame class indices) are a path through the cereal grammar."""
    network = cereal_grammar(classes)
    runs = [int(labels[0])] + [int(b) for a, b in zip(labels[:-1], labels[1:], strict=True) if a != b]
    current = {n for n in network.starts if network.labels[n] == runs[0]}
    for label in runs[1:]:
        current = {b for a, b in network.edges if a in current and network.labels[b] == label}
    return bool(current)


def test_the_grammar_acceptance_helper_rejects_out_of_order_sub_actions(data):
    index = {name: i for i, name in enumerate(data.classes)}
    ok = [
        "garbage",
        "open milk box",
        "pour milk",
        "garbage",
        "pour milk",
        "close milk box",
        "open cereal box",
    ]
    assert _accepted(np.repeat([index[n] for n in ok], 3), data.classes)
    for bad in (
        ["pour milk"],
        ["open milk box", "close milk box"],
        ["open cereal box", "garbage", "open cereal box"],
    ):
        assert not _accepted(
            np.repeat([index[n] for n in ["garbage", *bad]], [3, *[2] * len(bad)]), data.classes
        )


def test_one_hmm_per_class_recognises_its_training_segments(data, trained, cfg):
    assert len(trained.models) == len(data.classes) == 7
    assert all(m.n_states == cfg.model.hmm.states for m in trained.models)
    recognizer = hmm.Recognizer([trained], [1.0], cfg.model.hmm, data.classes)
    right = total = 0
    for r in _split(data, "train"):
        segments = hmm.test_segments(r)
        scores = recognizer.segment_scores(r, [(s, e) for _, s, e in segments])
        assert scores.shape == (len(segments), len(data.classes))
        right += int((scores.argmax(-1) == torch.tensor([c for c, _, _ in segments])).sum())
        total += len(segments)
    assert total > 0 and right / total > 0.5  # chance is 1/7


def test_test_segments_are_the_label_runs_of_at_least_three_frames(data):
    r = replace(data.recordings[0], labels=np.array([2, 2, 2, 0, 0, 6, 6, 6, 6, 1, 1, 1]))
    assert hmm.test_segments(r) == [(2, 0, 3), (6, 5, 9), (1, 9, 12)]


def test_fit_and_predict_saves_the_models_and_predicts_every_recording(cfg, data, tmp_path):
    train, val, test = (_split(data, s) for s in ("train", "val", "test"))
    val_pred, test_pred = hmm.fit_and_predict(cfg, AUDIO, data.classes, train, val, test, tmp_path)
    saved = torch.load(tmp_path / "hmms.pt", weights_only=False)
    assert saved["classes"] == list(data.classes) and saved["weights"] == [1.0]
    assert len(saved["parts"]) == 1 and len(saved["parts"][0]["models"]) == len(data.classes)
    assert tuple(saved["parts"][0]["spec"]["modalities"]) == ("audio",)
    for recordings, predictions in ((val, val_pred), (test, test_pred)):
        assert predictions["classes"] == list(data.classes)
        assert [f["id"] for f in predictions["frames"]] == [r.id for r in recordings]
        for f, r in zip(predictions["frames"], recordings, strict=True):
            assert f["pred"].shape == (len(r),) and np.array_equal(f["true"], r.labels)
            assert f["pred"].min() >= 0 and f["pred"].max() < len(data.classes)
        isolated = predictions["isolated"]
        expected = [(r.id, s, e) for r in recordings for _, s, e in hmm.test_segments(r)]
        assert isolated["segments"] == expected
        assert isolated["scores"].shape == (len(expected), len(data.classes))
        np.testing.assert_array_equal(isolated["pred"], isolated["scores"].argmax(-1))
        assert len(isolated["true"]) == len(expected)


def test_grammar_constrained_decoding_yields_only_allowed_label_sequences(cfg, data, trained):
    recordings = _split(data, "test") + _split(data, "val")
    constrained = OmegaConf.merge(cfg.model.hmm, {"grammar": True})
    predictions = hmm.predict(hmm.Recognizer([trained], [1.0], constrained, data.classes), recordings)
    for f in predictions["frames"]:
        assert _accepted(f["pred"], data.classes), f["id"]
    free = hmm.predict(hmm.Recognizer([trained], [1.0], cfg.model.hmm, data.classes), recordings)
    assert not all(_accepted(f["pred"], data.classes) for f in free["frames"])  # the constraint bites


def test_a_class_without_training_segments_raises_naming_it(cfg, data, tmp_path):
    close_cereal = data.classes.index("close cereal box")
    garbage = data.classes.index("garbage")
    train = [
        replace(r, labels=np.where(r.labels == close_cereal, garbage, r.labels))
        for r in _split(data, "train")
    ]
    with pytest.raises(ValueError, match="close cereal box"):
        hmm.fit_and_predict(
            cfg, AUDIO, data.classes, train, _split(data, "val"), _split(data, "test"), tmp_path
        )
