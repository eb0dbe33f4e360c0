"""`Predictor`: a categorization checkpoint (or a run's folds) classifying new recordings."""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mmnet.data.blas import one_blas_thread
from mmnet.data.cy101.behaviors import behavior as behavior_named
from mmnet.data.cy101.inputs import Preprocessing, RawRecording, from_arrays, normalise, read_folder
from mmnet.data.cy101.streaming import Timeline
from mmnet.data.problems import DatasetError
from mmnet.predict.prediction import Prediction
from mmnet.predict.stream import Stream
from mmnet.tasks.categorize.task import CategorizeTask

Recording = Path | str | RawRecording
"""An execution folder, or in-memory streams."""


class Predictor:
    """One behavior's categorization model (or several folds' models, averaged) with its preprocessing.

    Args:
        tasks: the loaded tasks, all of one behavior and class list (an ensemble's members).
        where: the checkpoint of each, for messages.
        device: where the models run (``cpu``, ``cuda``).

    Raises:
        ValueError: for tasks of different behaviors, classes or inputs.
    """

    def __init__(self, tasks: Sequence[CategorizeTask], where: Sequence[str], device: str = "cpu") -> None:
        self.tasks, self.where, self.device = list(tasks), list(where), torch.device(device)
        first = self.tasks[0].spec
        for task, path in zip(self.tasks[1:], self.where[1:], strict=True):
            if task.spec.classes != first.classes or task.spec.preprocessing != first.preprocessing:
                raise ValueError(
                    f"{path}: another behavior, class list or preprocessing than {self.where[0]}"
                )
        self.spec = first
        self.preprocessing = Preprocessing.of(first.preprocessing, self.where[0])
        self.modalities = list(first.modalities)
        for task in self.tasks:
            task.to(self.device).eval()

    @classmethod
    def from_checkpoint(cls, path: Path | str, device: str = "cpu") -> Predictor:
        """The model of one checkpoint file (a fold's ``best.ckpt``)."""
        return cls([load_task(path)], [str(path)], device)

    @classmethod
    def from_run(cls, run_dir: Path | str, ensemble: bool = False, device: str = "cpu") -> Predictor:
        """The best fold of a run by validation accuracy (ties: the first), or every fold's best checkpoint
        with ``ensemble``. Raises FileNotFoundError for a folder without finished folds."""
        folds = finished_folds(Path(run_dir))
        if not ensemble:
            folds = [max(folds, key=lambda f: f[1])]
        paths = [checkpoint for checkpoint, _ in folds]
        return cls([load_task(p) for p in paths], [str(p) for p in paths], device)

    @classmethod
    def load(cls, path: Path | str, ensemble: bool = False, device: str = "cpu") -> Predictor:
        """`from_run` for a folder, `from_checkpoint` for a file."""
        path = Path(path)
        return cls.from_run(path, ensemble, device) if path.is_dir() else cls.from_checkpoint(path, device)

    @property
    def behavior(self) -> str:
        return self.preprocessing.behavior

    @property
    def classes(self) -> tuple[str, ...]:
        return self.spec.classes

    def raw_inputs(self, recording: Recording, allow_missing: bool = False) -> dict[str, np.ndarray]:
        """The model inputs of one recording before normalisation (what the feature cache holds for it).

        Raises:
            DatasetError: for an unreadable stream, or a modality the model needs that the recording lacks
                (unless ``allow_missing``), naming the files.
            ValueError: for in-memory streams of the wrong shape, or ``allow_missing`` on a model not
                trained with modality dropout, or a recording with none of the model's modalities.
        """
        with one_blas_thread():
            if isinstance(recording, RawRecording):
                raw, missing = from_arrays(recording, self.preprocessing, self.modalities), []
            else:
                raw, missing = read_folder(recording, self.preprocessing, self.modalities)
        absent = [m for m in self.modalities if m not in raw]
        if absent and not allow_missing:
            if missing:
                raise DatasetError(missing, hint=f"The model reads {', '.join(self.modalities)}.")
            raise ValueError(f"the recording has no {', '.join(absent)}; the model reads {self.modalities}")
        if absent and not self._drops_modalities():
            raise ValueError(
                f"allow_missing: {self.where[0]} was not trained with modality dropout "
                "(model.fusion.modality_dropout > 0), so it has not learned to do without "
                f"{', '.join(absent)}"
            )
        if not raw:
            raise ValueError(
                f"the recording holds none of the modalities the model reads ({self.modalities})"
            )
        return raw

    def inputs(
        self, recording: Recording, allow_missing: bool = False, member: int = 0
    ) -> dict[str, np.ndarray]:
        """`raw_inputs` normalised with the statistics of model ``member`` (each fold has its own), as the
        datamodule batches them."""
        return normalise(self.raw_inputs(recording, allow_missing), self.tasks[member].spec.normalizer)

    def predict(self, recording: Recording, allow_missing: bool = False) -> Prediction:
        """Class probabilities of one recording (see `raw_inputs` for the errors)."""
        return self.predict_batch([recording], allow_missing)[0]

    def predict_batch(self, recordings: Sequence[Recording], allow_missing: bool = False) -> list[Prediction]:
        """`predict` for several recordings; those that hold the same modalities run as one batch."""
        raw = [self.raw_inputs(r, allow_missing) for r in recordings]
        out: list[Prediction | None] = [None] * len(recordings)
        for used in {tuple(x) for x in raw}:
            rows = [i for i, x in enumerate(raw) if tuple(x) == used]
            stacked = {m: np.stack([raw[i][m] for i in rows]) for m in used}
            for row, p in zip(rows, self.probabilities(stacked, list(used)), strict=True):
                source = "arrays" if isinstance(recordings[row], RawRecording) else str(recordings[row])
                out[row] = Prediction(self.classes, p, used, (self.behavior,), source)
        return out  # type: ignore[return-value]

    @torch.no_grad()
    def probabilities(self, raw: dict[str, np.ndarray], modalities: list[str]) -> np.ndarray:
        """``[B, n_classes]`` of a batch of unnormalised inputs: the mean over the models of their softmax
        (each model's inputs normalised with its own fold's statistics), in float64."""
        probs = []
        for task in self.tasks:
            batch = {
                m: torch.from_numpy(x).to(self.device)
                for m, x in normalise(raw, task.spec.normalizer).items()
            }
            probs.append(torch.softmax(task(batch, modalities).double(), dim=-1))
        return torch.stack(probs).mean(0).cpu().numpy()

    def stream(
        self,
        behavior: str | None = None,
        duration_s: float | None = None,
        timeline: Timeline | None = None,
        audio_rate_hz: float | None = None,
        modalities: Sequence[str] | None = None,
    ) -> Stream:
        """Anytime estimates over one interaction of the model's behavior (`mmnet.predict.stream`).

        Args:
            behavior: the behavior being performed, checked against the model's (None: the model's).
            duration_s: how long the interaction will last (default: the model's frame count at 10 fps);
                ignored with ``timeline``.
            timeline: each stream's length, e.g. `Timeline.of` a recording being replayed.
            audio_rate_hz: the audio chunks' rate (default: the features' 44.1 kHz).
            modalities: the streams that will be fed (default: all the model reads; fewer only for a
                model trained with modality dropout).

        Raises:
            ValueError: for another behavior, a duration that is not positive, or streams the model cannot
                do without.
        """
        if behavior is not None and behavior_named(behavior).name != self.behavior:
            raise ValueError(f"{self.where[0]} is a model of {self.behavior}, not of {behavior}")
        used = list(self.modalities if modalities is None else modalities)
        unknown = [m for m in used if m not in self.modalities]
        if unknown or not used:
            raise ValueError(f"stream modalities must be some of {self.modalities}, got {used}")
        if len(used) < len(self.modalities) and not self._drops_modalities():
            raise ValueError(
                f"{self.where[0]} was not trained with modality dropout, so it streams all of "
                f"{', '.join(self.modalities)}"
            )
        timeline = timeline or Timeline.nominal(self.preprocessing, duration_s)
        return Stream(self, timeline, audio_rate_hz, used)

    def _drops_modalities(self) -> bool:
        fusion = self.tasks[0].hparams.model.get("fusion") or {}
        return float(fusion.get("modality_dropout") or 0.0) > 0.0


def load_task(path: Path | str) -> CategorizeTask:
    """The categorization task of a checkpoint file, in eval mode on the CPU.

    Raises:
        FileNotFoundError: for a path that is not a file.
        ValueError: for a file that is not a readable checkpoint, or another task family's checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        found = sorted(path.glob("fold*/checkpoints/best.ckpt"))  # a run folder's
        example = f" such as {found[0]}" if found else ""
        raise FileNotFoundError(f"{path}: a folder; expected a checkpoint file{example}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError, OSError) as error:
        raise ValueError(f"{path}: not a readable checkpoint ({type(error).__name__}: {error})") from None
    hparams = checkpoint.get("hyper_parameters", {}) if isinstance(checkpoint, dict) else {}
    spec = hparams.get("spec") or {}
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint or not spec:
        raise ValueError(f"{path}: expected an mmnet checkpoint (a fold's best.ckpt), found no model in it")
    dataset = (spec.get("preprocessing") or {}).get("dataset")
    if spec.get("problem") != "classification" or dataset != "cy101":
        raise ValueError(
            f"{path}: a {spec.get('problem')} model of {dataset or 'other'} data; predict classifies CY101 "
            "recordings with a categorization checkpoint (task=categorize)"
        )
    task = CategorizeTask(**hparams)
    task.load_state_dict(checkpoint["state_dict"])
    return task.eval()


def finished_folds(run_dir: Path) -> list[tuple[Path, float]]:
    """``(best.ckpt, validation accuracy)`` of each finished fold of a run, in fold order.

    Raises:
        FileNotFoundError: for a folder without a finished fold that kept its checkpoint.
    """
    folds = []
    for metrics in sorted(run_dir.glob("fold*/metrics.json"), key=lambda p: int(p.parent.name[4:] or 0)):
        checkpoint = metrics.parent / "checkpoints" / "best.ckpt"
        if checkpoint.is_file():
            accuracy = json.loads(metrics.read_text()).get("val_accuracy")
            folds.append((checkpoint, float(accuracy) if accuracy is not None else float("-inf")))
    if not folds:
        raise FileNotFoundError(
            f"{run_dir}: no finished fold with a checkpoint (expected fold<k>/metrics.json and "
            "fold<k>/checkpoints/best.ckpt)"
        )
    return folds
