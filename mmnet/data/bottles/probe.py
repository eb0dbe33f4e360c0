"""How much each action tells about a bottle's content and fill: the bottles layout's calibration probe.

``python -m mmnet.data.bottles.probe DIR`` reads a bottles root, summarises each clip by the mean
and standard deviation over time of the paper's 21 MFCCs (30 ms Hamming window, 15 ms step, Sec. 5.2),
and scores a standardised logistic regression by stratified 6-fold cross-validation (5:1 train/test per
class, as the paper splits): per action, and with the four actions of one trial side by side (the paper's
"all actions"). It prints the accuracy on the content (12 classes) and on content x fill (34 classes).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import librosa
import numpy as np
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import StratifiedKFold, cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from mmnet.data.blas import on_one_blas_thread
from mmnet.data.bottles.layout import ACTIONS, BottleClip, find_clips, read_clip, validate
from mmnet.data.medicines import content_fill

N_MFCC = 21
WINDOW_S, STEP_S = 0.030, 0.015
FOLDS = 6


@on_one_blas_thread
def clip_features(samples: np.ndarray, rate_hz: int) -> np.ndarray:
    """Mean and standard deviation over time of 21 MFCCs: ``[N]`` samples -> ``[42]`` float32."""
    window, step = int(round(WINDOW_S * rate_hz)), int(round(STEP_S * rate_hz))
    mfcc = librosa.feature.mfcc(
        y=samples, sr=rate_hz, n_mfcc=N_MFCC, n_fft=window, hop_length=step, window="hamming", n_mels=40
    )
    return np.concatenate([mfcc.mean(axis=1), mfcc.std(axis=1)]).astype(np.float32)


def _accuracy(x: np.ndarray, labels: np.ndarray) -> float:
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    folds = StratifiedKFold(FOLDS, shuffle=True, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # convergence and tiny-class warnings on small roots
        predicted = cross_val_predict(model, x, labels, cv=folds)
    return float(np.mean(predicted == labels))


def probe(clips: Sequence[BottleClip]) -> dict[str, tuple[float, float]]:
    """(content accuracy, content x fill accuracy) per action and for ``"all four"``, in [0, 1]."""
    features = {clip.id: clip_features(*read_clip(clip)) for clip in clips}
    table = {}
    for action in ACTIONS:
        chosen = [c for c in clips if c.action == action]
        if chosen:
            x = np.stack([features[c.id] for c in chosen])
            table[action] = _scores(x, [(c.content, c.fill) for c in chosen])
    trials: dict[tuple[str, str, int], dict[str, np.ndarray]] = {}
    for clip in clips:
        trials.setdefault((clip.content, clip.fill, clip.trial), {})[clip.action] = features[clip.id]
    whole = {key: row for key, row in trials.items() if len(row) == len(ACTIONS)}
    if whole:
        x = np.stack([np.concatenate([row[a] for a in ACTIONS]) for row in whole.values()])
        table["all four"] = _scores(x, [key[:2] for key in whole])
    return table


def _scores(x: np.ndarray, labels: list[tuple[str, str]]) -> tuple[float, float]:
    """Accuracy on the content and on content x fill of rows ``x`` ``[N, D]`` labelled (content, fill)."""
    content = np.array([c for c, _ in labels])
    return _accuracy(x, content), _accuracy(x, np.array([content_fill(c, f) for c, f in labels]))


def format_table(table: dict[str, tuple[float, float]]) -> str:
    lines = ["| action | content | content x fill |", "|---|---|---|"]
    lines += [f"| {name} | {100 * c:.1f} | {100 * cf:.1f} |" for name, (c, cf) in table.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mmnet.data.bottles.probe", description=__doc__)
    parser.add_argument("root", type=Path, help="bottles dataset root")
    args = parser.parse_args(argv)
    try:
        clips, _ = validate(find_clips(args.root))
    except (FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(format_table(probe(clips)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
