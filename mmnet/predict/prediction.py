"""What a prediction is: one recording's (or one object's) class probabilities, and behaviors combined."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Prediction:
    """Class probabilities of one recording (or of one object over several behaviors).

    Attributes:
        classes: the class names, in the model's label order.
        probabilities: ``[n_classes]``, summing to 1.
        modalities: the modalities the estimate used.
        behaviors: the behaviors it combines (one for a single recording).
        source: what was classified (a folder, or ``"arrays"``).
    """

    classes: tuple[str, ...]
    probabilities: np.ndarray
    modalities: tuple[str, ...]
    behaviors: tuple[str, ...]
    source: str

    @property
    def label(self) -> str:
        """The most probable class."""
        return self.classes[int(np.argmax(self.probabilities))]

    def top(self, k: int = 5) -> list[tuple[str, float]]:
        """The ``k`` most probable classes with their probabilities, most probable first."""
        order = np.argsort(-self.probabilities, kind="stable")[:k]
        return [(self.classes[i], float(self.probabilities[i])) for i in order]

    def as_dict(self, k: int = 5) -> dict:
        """Plain values for JSON: the top ``k``, every probability, what was used."""
        return {
            "source": self.source,
            "behaviors": list(self.behaviors),
            "modalities": list(self.modalities),
            "top": [{"class": c, "probability": p} for c, p in self.top(k)],
            "probabilities": dict(zip(self.classes, map(float, self.probabilities), strict=True)),
        }


def combine(predictions: Sequence[Prediction]) -> Prediction:
    """One object's estimate from several behaviors' predictions: the normalised product of their
    probabilities (summed in log space).

    Raises:
        ValueError: for no predictions or predictions over different class lists.
    """
    if not predictions:
        raise ValueError("combine needs at least one prediction")
    classes = predictions[0].classes
    if any(p.classes != classes for p in predictions):
        raise ValueError("predictions over different class lists cannot be combined")
    log_p = np.sum([np.log(np.maximum(p.probabilities, 1e-300)) for p in predictions], axis=0)
    probs = np.exp(log_p - log_p.max())
    return Prediction(
        classes,
        probs / probs.sum(),
        tuple(sorted({m for p in predictions for m in p.modalities})),
        tuple(b for p in predictions for b in p.behaviors),
        ", ".join(p.source for p in predictions),
    )
