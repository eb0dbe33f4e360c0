"""The cereal paper's classical recogniser: one left-to-right HMM per label, Baum-Welch, free loop, Viterbi.

Per class (6 sub-actions + garbage) a `GaussianHMM` is initialised as the paper does (3 states, prior
(1, 0, 0), self and next transitions 0.5, last state absorbing, every state from the global mean and
covariance of the class's training frames) and trained by Baum-Welch on the class's labelled segments
(pair-specific views: `mmnet.data.cereal.views`).

- Isolated classification (the paper's Eq. 3): a test segment goes to the class whose model gives it the
  highest forward log-likelihood; with several pair views, a model scores a segment by its best pair.
- Continuous recognition: the per-class models composed into the free loop (each model's last state leads
  to every model's first state, with ``exit_prob``), or into the grammar-constrained network
  (`mmnet.tasks.segment.grammar`), decoded by Viterbi; a state's emission at a frame is its model's, on
  the best pair view at that frame.
- Late fusion: one set of models per modality; log-likelihoods and emissions add, the pose ones weighted
  (1 for ``late``; for ``learned``, the weight that classifies the validation segments best).
"""

from __future__ import annotations

import logging
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig
from rich.progress import track

from mmnet.data.cereal.features import RecordingFeatures
from mmnet.data.cereal.views import FrameScalers, ViewSpec, label_segments, training_segments, views
from mmnet.errors import ConfigError
from mmnet.models.hmm import GaussianHMM, Network, compose, frames_to_labels, viterbi
from mmnet.tasks.segment.grammar import cereal_grammar, free_loop_network

log = logging.getLogger(__name__)

MIN_SEGMENT_FRAMES = 3
LEARNED_POSE_WEIGHTS = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0)


class LabelHMMs:
    """One trained HMM per class over one `ViewSpec`."""

    def __init__(self, models: list[GaussianHMM], spec: ViewSpec, scaler: FrameScalers) -> None:
        self.models, self.spec, self.scaler = models, spec, scaler

    @classmethod
    def fit(
        cls,
        recordings: list[RecordingFeatures],
        spec: ViewSpec,
        scaler: FrameScalers,
        hmm: DictConfig,
        classes: tuple[str, ...],
        seed: int = 0,
        progress: bool = False,
    ) -> LabelHMMs:
        """Train one HMM per class of ``classes`` (the data's label order) on its segments in ``recordings``.

        Raises:
            ValueError: naming a class with no training segment of at least 3 frames.
        """
        segments = training_segments(recordings, spec, scaler, MIN_SEGMENT_FRAMES, classes)
        models = []
        generator = torch.Generator().manual_seed(seed)
        for c in track(
            range(len(classes)), description=f"HMMs ({'+'.join(spec.modalities)})", disable=not progress
        ):
            sequences = [torch.from_numpy(s).double() for s in segments[c]]
            if not sequences:
                raise ValueError(
                    f"no training segment of {classes[c]!r} with at least {MIN_SEGMENT_FRAMES} frames: "
                    "every class needs one to train its HMM"
                )
            model = GaussianHMM(
                hmm.states,
                sequences[0].shape[1],
                emission=hmm.emission,
                n_components=hmm.components if hmm.emission == "gmm" else 1,
                mixture_covariance=hmm.covariance,
                min_covar=hmm.min_covar,
                dtype=torch.float64,
            )
            model.init_left_to_right(sequences, generator=generator)
            model.fit(sequences, n_iter=hmm.iterations, tol=hmm.tol)
            models.append(model)
        return cls(models, spec, scaler)

    def _views(self, recording: RecordingFeatures) -> list[torch.Tensor]:
        return [torch.from_numpy(v).double() for v in views(recording, self.spec, self.scaler)]

    def segment_scores(self, recording: RecordingFeatures, bounds: list[tuple[int, int]]) -> torch.Tensor:
        """``[N, L]`` log-likelihood of each segment ``(start, end)`` under each class model (best pair)."""
        pieces = [v[s:e] for v in self._views(recording) for s, e in bounds]
        n_views = len(pieces) // max(len(bounds), 1)
        scores = torch.stack([m.score(pieces) for m in self.models], dim=-1)
        return scores.reshape(n_views, len(bounds), len(self.models)).amax(0)

    def frame_emissions(self, recording: RecordingFeatures) -> list[torch.Tensor]:
        """Per class, ``[1, T, S]`` state log-emissions at each frame (best pair view per frame and state)."""
        x = torch.stack(self._views(recording))
        return [m.emission.log_prob(x).amax(0, keepdim=True) for m in self.models]

    def save(self) -> dict:
        return {
            "spec": asdict(self.spec),
            "scaler": self.scaler.as_dict(),
            "models": [m.state_dict() for m in self.models],
        }


class Recognizer:
    """Per-modality `LabelHMMs` with weights; their scores add (one part: the paper's early fusion)."""

    def __init__(
        self, parts: list[LabelHMMs], weights: list[float], hmm: DictConfig, classes: tuple[str, ...]
    ) -> None:
        self.parts, self.weights, self.classes = parts, list(weights), tuple(classes)
        trans = [m.log_trans.exp() for m in parts[0].models]
        network = cereal_grammar(self.classes) if hmm.grammar else free_loop_network(len(self.classes))
        self.composite = compose(
            trans,
            Network.from_edges(network.labels, network.edges, network.starts),
            exit_prob=hmm.exit_prob,
        )

    def segment_scores(self, recording: RecordingFeatures, bounds: list[tuple[int, int]]) -> torch.Tensor:
        return sum(
            w * p.segment_scores(recording, bounds) for w, p in zip(self.weights, self.parts, strict=True)
        )

    def decode(self, recording: RecordingFeatures) -> np.ndarray:
        """``[T]`` class index of every frame: Viterbi through the composite."""
        per_part = [p.frame_emissions(recording) for p in self.parts]
        per_label = [
            sum(w * part[c] for w, part in zip(self.weights, per_part, strict=True))
            for c in range(len(self.classes))
        ]
        c = self.composite
        paths, _ = viterbi(c.log_start, c.log_trans, c.log_emission(per_label))
        return frames_to_labels(paths, c.state_label)[0].numpy()


def test_segments(recording: RecordingFeatures) -> list[tuple[int, int, int]]:
    """The labelled segments of a recording that isolated classification tests (>= 3 frames)."""
    return [(c, s, e) for c, s, e in label_segments(recording.labels) if e - s >= MIN_SEGMENT_FRAMES]


def predict(recognizer: Recognizer, recordings: list[RecordingFeatures], progress: bool = False) -> dict:
    """Isolated and continuous predictions on ``recordings`` (the format of ``predictions.pt``)."""
    frames, iso_true, iso_scores, iso_where = [], [], [], []
    for r in track(recordings, description="decoding", disable=not progress):
        segments = test_segments(r)
        if segments:
            iso_scores.append(recognizer.segment_scores(r, [(s, e) for _, s, e in segments]))
            iso_true += [c for c, _, _ in segments]
            iso_where += [(r.id, s, e) for _, s, e in segments]
        frames.append(
            {
                "id": r.id,
                "subject": r.subject,
                "times_s": r.times_s,
                "true": r.labels,
                "pred": recognizer.decode(r),
            }
        )
    scores = torch.cat(iso_scores) if iso_scores else torch.empty(0, len(recognizer.classes))
    return {
        "classes": list(recognizer.classes),
        "frames": frames,
        "isolated": {
            "true": np.array(iso_true, dtype=np.int64),
            "pred": scores.argmax(-1).numpy(),
            "scores": scores.float().numpy(),
            "segments": iso_where,
        },
    }


def _isolated_accuracy(recognizer: Recognizer, recordings: list[RecordingFeatures]) -> float:
    right = total = 0
    for r in recordings:
        segments = test_segments(r)
        if segments:
            pred = recognizer.segment_scores(r, [(s, e) for _, s, e in segments]).argmax(-1)
            right += int((pred == torch.tensor([c for c, _, _ in segments])).sum())
            total += len(segments)
    return right / max(total, 1)


def fit_and_predict(
    cfg: DictConfig,
    spec: ViewSpec,
    classes: tuple[str, ...],
    train: list[RecordingFeatures],
    val: list[RecordingFeatures],
    test: list[RecordingFeatures],
    fold_dir: Path,
) -> tuple[dict, dict]:
    """Train on ``train``, choose the learned fusion weight on ``val``, predict ``val`` and ``test``;
    the trained models go to ``fold_dir/hmms.pt``."""
    hmm, fusion = cfg.model.hmm, cfg.model.fusion
    scaler = FrameScalers.fit(train)
    if fusion == "early" or len(spec.modalities) == 1:
        parts, weights = [LabelHMMs.fit(train, spec, scaler, hmm, classes, cfg.seed, cfg.progress)], [1.0]
    elif fusion in ("late", "learned"):
        parts = [
            LabelHMMs.fit(train, spec.only(m), scaler, hmm, classes, cfg.seed, cfg.progress)
            for m in spec.modalities
        ]
        weights = [1.0, 1.0]
    else:
        raise ConfigError(f"model.fusion={fusion!r}: expected 'early', 'late' or 'learned'")
    recognizer = Recognizer(parts, weights, hmm, classes)
    if fusion == "learned" and len(parts) == 2:
        accuracy = {}
        for w in LEARNED_POSE_WEIGHTS:
            recognizer.weights = [1.0, w]
            accuracy[w] = _isolated_accuracy(recognizer, val)
        best = max(accuracy, key=accuracy.get)
        recognizer.weights = [1.0, best]
        log.info("learned fusion: pose weight %g (validation isolated accuracy %.3f)", best, accuracy[best])
    torch.save(
        {"parts": [p.save() for p in parts], "weights": recognizer.weights, "classes": list(classes)},
        fold_dir / "hmms.pt",
    )
    return predict(recognizer, val, cfg.progress), predict(recognizer, test, cfg.progress)
