"""Spec: the dict and JSON round trips, and the three dict layouts of checkpoints written before it."""

from __future__ import annotations

import json

import pytest

from mmnet.spec import ModalitySpec, Spec


def _recording_spec() -> Spec:
    return Spec(
        problem="classification",
        resolution="recording",
        classes=("ball", "can", "cup"),
        modalities={
            "vision": ModalitySpec((8, 3, 32, 32), rate_hz=10.0, dtype="uint8"),
            "audio": ModalitySpec((2, 64, None), rate_hz=None),
        },
        normalizer={"vision": {"mean": [0.4, 0.5, 0.6], "std": [0.2, 0.2, 0.3]}},
    )


def _frame_spec() -> Spec:
    return Spec(
        problem="segmentation",
        resolution="frame",
        classes=("idle", "pour"),
        modalities={
            "audio": ModalitySpec((None, 5), rate_hz=7.5, columns=(0, 5)),
            "pose": ModalitySpec((None, 12), rate_hz=7.5, columns=(5, 17)),
        },
        frame_rate_hz=7.5,
        normalizer={"audio": {"mean": [0.0] * 5, "std": [1.0] * 5}},
    )


@pytest.mark.parametrize("make", [_recording_spec, _frame_spec])
def test_as_dict_from_dict_round_trip(make):
    spec = make()
    d = spec.as_dict()
    back = Spec.from_dict(d)
    assert back == spec
    assert back.as_dict() == d
    assert list(back.modalities) == list(spec.modalities)  # batching order is kept


@pytest.mark.parametrize("make", [_recording_spec, _frame_spec])
def test_json_round_trip(make):
    spec = make()
    text = json.dumps(spec.as_dict())
    back = Spec.from_dict(json.loads(text))
    assert back == spec
    assert isinstance(back.classes, tuple)
    for m in back.modalities.values():
        assert isinstance(m.shape, tuple)
        assert m.columns is None or isinstance(m.columns, tuple)


def test_as_dict_is_plain():
    d = _frame_spec().as_dict()
    assert d["classes"] == ["idle", "pour"]
    pose = {"shape": [None, 12], "rate_hz": 7.5, "dtype": "float32", "columns": [5, 17]}
    assert d["modalities"]["pose"] == pose
    assert _recording_spec().as_dict()["modalities"]["audio"]["columns"] is None


def test_from_dict_of_a_spec_returns_it():
    spec = _recording_spec()
    assert Spec.from_dict(spec) is spec


def test_in_features():
    assert _frame_spec().in_features == 17
    assert _recording_spec().in_features == 0


def test_legacy_exploration_layout():
    d = {
        "classes": ["ball", "can"],
        "resolution": "recording",
        "modalities": {
            "vision": {"shape": [8, 3, 32, 32], "dtype": "uint8", "rate_hz": 10.0},
            "audio": {"shape": [2, 64, 40], "dtype": "float32", "rate_hz": 31.25},
        },
        "normalizer": {"audio": {"mean": [1.0, 2.0], "std": [3.0, 4.0]}},
    }
    spec = Spec.from_dict(d)
    assert spec.problem == "classification"
    assert spec.resolution == "recording"
    assert spec.classes == ("ball", "can")
    assert list(spec.modalities) == ["vision", "audio"]
    assert spec.modalities["vision"] == ModalitySpec((8, 3, 32, 32), rate_hz=10.0, dtype="uint8")
    assert spec.modalities["audio"] == ModalitySpec((2, 64, 40), rate_hz=31.25, dtype="float32")
    assert spec.normalizer == {"audio": {"mean": [1.0, 2.0], "std": [3.0, 4.0]}}
    assert spec.frame_rate_hz is None
    assert spec.in_features == 0
    assert Spec.from_dict(spec.as_dict()) == spec


def test_legacy_exploration_defaults():
    spec = Spec.from_dict({"classes": [0, 1], "modalities": {"haptic": {"shape": [10, 7]}}})
    assert spec.classes == ("0", "1")  # class names are strings
    assert spec.modalities["haptic"] == ModalitySpec((10, 7), rate_hz=None, dtype="float32")
    assert spec.normalizer == {}


def test_legacy_older_normalizer_layout_is_converted():
    d = {
        "classes": ["a"],
        "modalities": {"vision": {"shape": [4, 3, 8, 8], "dtype": "uint8", "rate_hz": 5.0}},
        "normalizer": {"mean": {"vision": [0.1, 0.2, 0.3]}, "std": {"vision": [0.4, 0.5, 0.6]}},
    }
    spec = Spec.from_dict(d)
    assert spec.normalizer == {"vision": {"mean": [0.1, 0.2, 0.3], "std": [0.4, 0.5, 0.6]}}


def test_legacy_cereal_layout():
    d = {
        "classes": ["idle", "pour", "scoop"],
        "in_features": 17,
        "modality_columns": {"audio": [0, 5], "pose": [5, 17]},
        "frame_rate_hz": 30.0,
        "frame_stride": 4,
    }
    spec = Spec.from_dict(d)
    assert spec.problem == "segmentation"
    assert spec.resolution == "frame"
    assert spec.classes == ("idle", "pour", "scoop")
    assert spec.frame_rate_hz == 30.0
    assert list(spec.modalities) == ["audio", "pose"]
    assert spec.modalities["audio"].columns == (0, 5)
    assert spec.modalities["pose"].columns == (5, 17)
    assert spec.modalities["audio"].shape == (None, 5)
    assert spec.modalities["pose"].shape == (None, 12)
    assert spec.modalities["pose"].rate_hz == 30.0
    assert spec.in_features == d["in_features"]
    assert Spec.from_dict(json.loads(json.dumps(spec.as_dict()))) == spec


def test_legacy_bottles_layout():
    spec = Spec.from_dict({"classes": ["empty", "half", "full"], "input_shape": [21]})
    assert spec.problem == "classification"
    assert spec.resolution == "recording"
    assert spec.classes == ("empty", "half", "full")
    assert spec.modalities == {"audio": ModalitySpec((None, 21))}
    assert spec.frame_rate_hz is None
    assert spec.in_features == 0


def test_empty_classes_raise():
    with pytest.raises(ValueError, match="class"):
        Spec("classification", "recording", (), {"audio": ModalitySpec((None, 21))})
    with pytest.raises(ValueError, match="class"):
        Spec.from_dict({"classes": [], "input_shape": [21]})
    d = _recording_spec().as_dict()
    d["classes"] = []
    with pytest.raises(ValueError, match="class"):
        Spec.from_dict(d)


def test_frame_resolution_without_rate_raises():
    with pytest.raises(ValueError, match="frame_rate_hz"):
        Spec("segmentation", "frame", ("a",), {"x": ModalitySpec((None, 3), columns=(0, 3))})
    d = _frame_spec().as_dict()
    d["frame_rate_hz"] = None
    with pytest.raises(ValueError, match="frame_rate_hz"):
        Spec.from_dict(d)
    del d["frame_rate_hz"]
    with pytest.raises(ValueError, match="frame_rate_hz"):
        Spec.from_dict(d)


def test_spec_is_frozen():
    spec = _recording_spec()
    with pytest.raises(AttributeError):
        spec.classes = ("x",)  # type: ignore[misc]
