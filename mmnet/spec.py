"""The one contract between data and models: what a datamodule publishes and a task or model reads.

Modelled on pyannote.audio's ``Specifications``. Every datamodule's ``spec`` is a `Spec`; a task sizes
its model from it and saves it in every checkpoint (as :meth:`Spec.as_dict`, plain lists and strings),
so inference, the report and the notebook need no dataset. It lives beside the layers rather than in
``mmnet.data``, since models read it and never import the data layer.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

Problem = Literal["classification", "segmentation", "grounding"]
Resolution = Literal["recording", "frame"]


@dataclass(frozen=True)
class ModalitySpec:
    """One input stream of an example.

    Attributes:
        shape: one example's shape (``[T, 3, H, W]`` video, ``[2, F, Ta]`` audio); ``None`` for an axis
            whose length varies between examples (time, for whole recordings).
        rate_hz: the frame rate of its time axis (Hz), where it has one.
        dtype: the numpy dtype name of the stream as batched.
        columns: where the stream sits in a shared feature matrix ``[T, D]`` (start, stop), for
            datasets whose modalities are columns of one matrix; ``None`` otherwise.
    """

    shape: tuple[int | None, ...]
    rate_hz: float | None = None
    dtype: str = "float32"
    columns: tuple[int, int] | None = None


@dataclass(frozen=True)
class Spec:
    """What a model needs of its data.

    Attributes:
        problem: ``classification`` (one label per example), ``segmentation`` (a label per frame) or
            ``grounding`` (a box in an image per text expression).
        resolution: ``recording`` (labels per example) or ``frame`` (labels per frame at ``frame_rate_hz``).
        classes: the class names, in label order (grounding: the object kinds the images hold).
        modalities: name -> `ModalitySpec`, in the order the datamodule batches them.
        frame_rate_hz: the rate of the labels and of the model's steps, for ``frame`` resolution (Hz).
        normalizer: the training statistics of each modality, ``{name: {"mean": [...], "std": [...]}}``:
            the datamodule applies them, but for uint8 video, which the model normalises on the device
            (``vision``: per RGB channel in [0, 1]); inference on raw recordings needs them too.
        vocabulary: the words a text stream's token ids index (id 0 pads, id 1 is unknown); empty for
            data without text.
        preprocessing: how the datamodule's inputs were made from raw recordings, so that inference can
            make them the same way from a new one (`mmnet.predict`): the raw ``dataset`` layout, the
            ``behavior``, ``n_frames``, the ``features`` settings and their code's ``feature_version``;
            empty where a datamodule does not say.
    """

    problem: Problem
    resolution: Resolution
    classes: tuple[str, ...]
    modalities: dict[str, ModalitySpec]
    frame_rate_hz: float | None = None
    normalizer: dict[str, dict[str, list]] = field(default_factory=dict)
    vocabulary: tuple[str, ...] = ()
    preprocessing: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.classes:
            raise ValueError("Spec.classes must list at least one class")
        if self.resolution == "frame" and not self.frame_rate_hz:
            raise ValueError("a frame-resolution Spec needs frame_rate_hz")

    @property
    def in_features(self) -> int:
        """The width of the shared feature matrix the column modalities make up."""
        return max((m.columns[1] for m in self.modalities.values() if m.columns), default=0)

    def as_dict(self) -> dict:
        """Plain lists and strings (what checkpoints and JSON hold)."""
        return {
            "problem": self.problem,
            "resolution": self.resolution,
            "classes": list(self.classes),
            "modalities": {
                name: {
                    "shape": list(m.shape),
                    "rate_hz": m.rate_hz,
                    "dtype": m.dtype,
                    "columns": list(m.columns) if m.columns else None,
                }
                for name, m in self.modalities.items()
            },
            "frame_rate_hz": self.frame_rate_hz,
            "normalizer": self.normalizer,
            "vocabulary": list(self.vocabulary),
            "preprocessing": self.preprocessing,
        }

    @classmethod
    def from_dict(cls, d: Spec | Mapping) -> Spec:
        """The inverse of :meth:`as_dict`; also reads the dict specs of checkpoints written before `Spec`."""
        if isinstance(d, Spec):
            return d
        if "problem" not in d:
            return _from_legacy(d)
        modalities = {
            name: ModalitySpec(
                shape=tuple(m["shape"]),
                rate_hz=m.get("rate_hz"),
                dtype=m.get("dtype", "float32"),
                columns=tuple(m["columns"]) if m.get("columns") else None,
            )
            for name, m in d["modalities"].items()
        }
        return cls(
            problem=d["problem"],
            resolution=d["resolution"],
            classes=tuple(d["classes"]),
            modalities=modalities,
            frame_rate_hz=d.get("frame_rate_hz"),
            normalizer=dict(d.get("normalizer") or {}),
            vocabulary=tuple(d.get("vocabulary") or ()),
            preprocessing=dict(d.get("preprocessing") or {}),
        )


def _from_legacy(d: Mapping) -> Spec:
    """The three dict layouts of the first releases: exploration, cereal and bottle datamodules'."""
    classes = tuple(str(c) for c in d["classes"])
    if "modality_columns" in d:  # cereal: frames of a shared [T, D] matrix
        modalities = {
            name: ModalitySpec((None, b - a), d["frame_rate_hz"], columns=(a, b))
            for name, (a, b) in d["modality_columns"].items()
        }
        return Spec("segmentation", "frame", classes, modalities, frame_rate_hz=d["frame_rate_hz"])
    if "input_shape" in d:  # bottles: one audio feature stream
        shape = tuple(d["input_shape"])
        return Spec("classification", "recording", classes, {"audio": ModalitySpec((None, *shape))})
    modalities = {
        name: ModalitySpec(tuple(m["shape"]), m.get("rate_hz"), m.get("dtype", "float32"))
        for name, m in d["modalities"].items()
    }
    normalizer = dict(d.get("normalizer") or {})
    if isinstance(normalizer.get("mean"), Mapping):  # {"mean": {name: ...}, "std": {name: ...}}
        normalizer = {
            name: {"mean": mean, "std": normalizer["std"][name]} for name, mean in normalizer["mean"].items()
        }
    return Spec("classification", "recording", classes, modalities, normalizer=normalizer)
