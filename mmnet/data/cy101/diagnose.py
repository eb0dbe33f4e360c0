"""How much each modality tells about the category, by a simple probe under the object-based folds.

``python -m mmnet.data.cy101.diagnose DIR --behavior shake [--behavior lift ...]`` reads a CY101-layout root,
builds (or reuses) its feature cache, pools each modality's features over time and fits a logistic
regression (scikit-learn, standardised inputs) on each fold's training and validation objects, then
scores it on the fold's test objects. It prints the mean accuracy over the 5 folds per behavior and
modality: the calibration table of the synthetic data, and a sanity check for real data.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from mmnet.data.cy101.behaviors import BEHAVIORS, behavior
from mmnet.data.cy101.cache import FeatureCache
from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.cy101.layout import read_cy101
from mmnet.data.splits import object_folds

MODALITIES = ("vision", "audio", "haptic")


def _segments(x: np.ndarray, n: int) -> np.ndarray:
    """Mean over ``n`` equal time segments of ``x`` ``[N, C, T]`` -> ``[N, C * n]``."""
    parts = np.array_split(x, n, axis=-1)
    return np.concatenate([p.mean(axis=-1) for p in parts], axis=1)


def pooled(features: FeatureSet, modality: str, chunk: int = 64) -> np.ndarray:
    """Fixed-size summary of each row's stream: ``[N, D]`` float32.

    Vision: the mean frame block-averaged to 18x24 RGB, and the standard deviation over time at 9x12.
    Audio: per (channel, mel band) mean and standard deviation over time.
    Haptic: per joint mean, standard deviation, range, and means over 8 time segments.
    """
    array = features.arrays[modality]
    out = []
    for start in range(0, len(features), chunk):
        x = np.asarray(array[start : start + chunk], dtype=np.float32)
        if modality == "vision":
            n, t, c, h, w = x.shape
            fine = x.reshape(n, t, c, 18, h // 18, 24, w // 24).mean(axis=(4, 6)) / 255.0
            coarse = fine.reshape(n, t, c, 9, 2, 12, 2).mean(axis=(4, 6)).reshape(n, t, -1)
            out.append(np.concatenate([fine.mean(axis=1).reshape(n, -1), coarse.std(axis=1)], axis=1))
        elif modality == "audio":
            flat = x.reshape(x.shape[0], -1, x.shape[-1])
            out.append(np.concatenate([flat.mean(-1), flat.std(-1)], axis=1))
        else:
            out.append(
                np.concatenate([x.mean(-1), x.std(-1), x.max(-1) - x.min(-1), _segments(x, 8)], axis=1)
            )
    return np.concatenate(out).astype(np.float32)


def probe_accuracy(x: np.ndarray, features: FeatureSet, k: int = 5) -> list[float]:
    """Per-fold test accuracy of a standardised logistic regression trained on train + val objects."""
    labels = features.labels
    scores = []
    for fold in object_folds(features.objects, features.categories, k):
        fit_rows = np.concatenate([fold.train, fold.val])
        model = make_pipeline(StandardScaler(), LogisticRegression(C=0.5, max_iter=300))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(x[fit_rows], labels[fit_rows])
        scores.append(float((model.predict(x[fold.test]) == labels[fold.test]).mean()))
    return scores


def diagnose(root: Path, behavior_names: list[str], cache_root: Path, progress: bool = True) -> dict:
    """Probe accuracy (mean over folds, in [0, 1]) per behavior and modality; None where absent."""
    table = {}
    settings = ExplorationFeatures()
    cache = FeatureCache(cache_root, progress=progress)
    for name in behavior_names:
        b = behavior(name)
        index = read_cy101(root, [b])
        # named like the training runs' data (data/cy101_synth -> cy101_synth), so both share the entries
        features = cache.load(Path(root).resolve().name, b, settings, index)
        table[b.name] = {
            m: (
                float(np.mean(probe_accuracy(pooled(features, m), features)))
                if m in features.arrays
                else None
            )
            for m in MODALITIES
        }
    return table


def format_table(table: dict, n_classes: int | None = None) -> str:
    header = "| behavior | " + " | ".join(MODALITIES) + " |"
    lines = [header, "|" + "---|" * (len(MODALITIES) + 1)]
    for name, row in table.items():
        cells = [f"{100 * row[m]:.1f}" if row[m] is not None else "-" for m in MODALITIES]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if n_classes:
        lines.append(f"\nChance: {100 / n_classes:.1f}%. Probe accuracy (%) under object-based 5-fold CV.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mmnet.data.cy101.diagnose", description=__doc__.split("\n")[0]
    )
    parser.add_argument("root", type=Path, help="CY101-layout dataset root")
    parser.add_argument("--behavior", action="append", help="paper or folder name (repeatable; default: all)")
    parser.add_argument("--cache", type=Path, default=Path(".cache/features"), help="feature cache folder")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    names = args.behavior or list(BEHAVIORS)
    try:
        table = diagnose(args.root, names, args.cache, progress=not args.quiet)
    except (ValueError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(format_table(table, 20))
    return 0


if __name__ == "__main__":
    sys.exit(main())
