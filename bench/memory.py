"""Peak resident memory of the main job, and how it grows when the dataset doubles.

Runs ``python train.py`` (the main job's config: ``model=fusion behavior=shake``) once per dataset size,
each in its own child process. Its folds train at once in forked processes (``parallel_folds``), so the
run's memory is that of its whole process tree: every 0.2 s the wrapper sums the proportional set size
(PSS, ``/proc/<pid>/smaps_rollup``: a page shared by n processes counts 1/n in each, so the sum is what
the run holds) over the run and its descendants, and reports the peak of that sum; beside it, the largest
single process's peak resident set size (``ru_maxrss`` of the wrapper's children), the figure measured
before folds ran at once. The default is folds 0 and 1 of one epoch, at once, which passes every stage
whose memory scales with the data (generation, the feature cache, normalisation, a training epoch,
validation, the test predictions over time); ``--full`` runs the whole five-fold job. Sizes are CY101's
5 objects per category and ``data.generate.objects_per_category=10``, each generated once into its own
folder under ``--data``; the object folds hold out one object of each category, so the doubled set has
``cv.k=10`` folds (of which two are run without ``--full``).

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
import json, resource, subprocess, sys, tempfile, time

def tree(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            children = [int(c) for c in f.read().split()]
    except OSError:
        return []
    return [pid] + [p for c in children for p in tree(c)]

def pss_kib(pid):
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("Pss:"))
    except (OSError, StopIteration):
        return 0

start = time.perf_counter()
with tempfile.TemporaryFile("w+") as log:
    child = subprocess.Popen(sys.argv[1:], stdout=log, stderr=subprocess.STDOUT, text=True)
    peak_pss = 0
    while child.poll() is None:
        peak_pss = max(peak_pss, sum(pss_kib(p) for p in tree(child.pid)))
        time.sleep(0.2)
    log.seek(0)
    tail = log.read()[-2000:]
print(json.dumps({"rc": child.returncode, "peak_pss_kib": peak_pss,
                  "peak_rss_kib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
                  "seconds": time.perf_counter() - start, "tail": tail}))
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "memory", help="generated data here")
    parser.add_argument("--full", action="store_true", help="all five folds at the default epochs")
    parser.add_argument("overrides", nargs="*", help="train config overrides")
    return parser.parse_args(argv)


def peak_of(objects: int, args: argparse.Namespace, out: Path) -> dict:
    """The peak PSS of the run's processes together and the largest process's peak RSS (KiB), wall seconds
    and exit status of one ``train.py`` run."""
    command = [
        sys.executable,
        str(ROOT / "train.py"),
        f"data.root={args.data / f'objects{objects}'}",
        f"data.generate.objects_per_category={objects}",
        f"cv.k={objects}",  # object folds hold out one object per category: k is the objects per category
        f"cache_dir={args.data / 'cache'}",
        "progress=false",
        f"hydra.run.dir={out / f'objects{objects}'}",
        *([] if args.full else ["cv.folds=[0,1]", "trainer.max_epochs=1"]),
        *args.overrides,
    ]
    done = subprocess.run([sys.executable, "-c", WRAPPER, *command], capture_output=True, text=True)
    if done.returncode != 0 or not done.stdout.strip():
        raise SystemExit(f"the memory wrapper failed:\n{done.stderr[-2000:]}")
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
            pss, rss = result["peak_pss_kib"] / 2**20, result["peak_rss_kib"] / 2**20
            rows.append((objects, pss, rss, time.perf_counter() - start))
    what = "five folds" if args.full else "folds 0 and 1, one epoch"
    if args.overrides:
        what += ", then " + " ".join(args.overrides)
    print(f"\ntrain.py (fusion, shake, {what}), peak memory of the run's processes together (PSS)")
    header = ("objects per category", "recordings", "peak GiB", "largest process", "seconds")
    print("{:>20} {:>11} {:>9} {:>16} {:>8}".format(*header))
    for objects, pss, rss, seconds in rows:
        print(f"{objects:>20} {objects * 20 * 5:>11} {pss:>9.2f} {rss:>16.2f} {seconds:>8.0f}")
    ratio = rows[1][1] / rows[0][1]
    print(f"peak, doubled data / default: {ratio:.2f}x (targets: within 1.10x, and at most 4 GiB)")


if __name__ == "__main__":
    main()
