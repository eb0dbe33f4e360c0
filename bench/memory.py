"""Peak resident memory of the main job, and how it grows when the dataset doubles.

Runs ``python train.py`` (the main job's config: ``model=fusion behavior=shake``) once per dataset size,
each in its own child process, and reads that child's peak resident set size (``ru_maxrss`` of the
children of a fresh wrapper process, so one run's peak never hides another's). The default is one fold of
one epoch, which passes every stage whose memory scales with the data (generation, the feature cache,
normalisation, a training epoch, validation, the test predictions over time); ``--full`` runs the whole
five-fold job. Sizes are CY101's 5 objects per category and ``data.generate.objects_per_category=10``,
each generated once into its own folder under ``--data``; the object folds hold out one object of each
category, so the doubled set has ``cv.k=10`` folds (of which one is run without ``--full``).

    python bench/memory.py [--data data/memory] [--full] [OVERRIDE ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

WRAPPER = """
import resource, subprocess, sys, json, time
start = time.perf_counter()
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"rc": done.returncode, "peak_kib": peak_kib, "seconds": time.perf_counter() - start,
                  "tail": (done.stdout + done.stderr)[-2000:]}))
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "memory", help="generated data here")
    parser.add_argument("--full", action="store_true", help="all five folds at the default epochs")
    parser.add_argument("overrides", nargs="*", help="train config overrides")
    return parser.parse_args(argv)


def peak_of(objects: int, args: argparse.Namespace, out: Path) -> dict:
    """The peak RSS (KiB), wall seconds and exit status of one ``train.py`` run."""
    command = [
        sys.executable,
        str(ROOT / "train.py"),
        f"data.root={args.data / f'objects{objects}'}",
        f"data.generate.objects_per_category={objects}",
        f"cv.k={objects}",  # object folds hold out one object per category: k is the objects per category
        f"cache_dir={args.data / 'cache'}",
        "progress=false",
        f"hydra.run.dir={out / f'objects{objects}'}",
        *([] if args.full else ["cv.folds=[0]", "trainer.max_epochs=1"]),
        *args.overrides,
    ]
    done = subprocess.run([sys.executable, "-c", WRAPPER, *command], capture_output=True, text=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if result["rc"] != 0:
        raise SystemExit(f"train.py failed for {objects} objects per category:\n{result['tail']}")
    return result


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for objects in (5, 10):
            start = time.perf_counter()
            result = peak_of(objects, args, Path(tmp))
            rows.append((objects, result["peak_kib"] / 2**20, time.perf_counter() - start))
    what = "five folds" if args.full else "fold 0, one epoch"
    print(f"\ntrain.py (fusion, shake, {what}), peak resident memory of the training process")
    print(f"{'objects per category':>20} {'recordings':>11} {'peak GiB':>9} {'seconds':>8}")
    for objects, peak, seconds in rows:
        print(f"{objects:>20} {objects * 20 * 5:>11} {peak:>9.2f} {seconds:>8.0f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"peak, doubled data / default: {ratio:.2f}x (targets: within 1.10x, and at most 4 GiB)")


if __name__ == "__main__":
    main()
