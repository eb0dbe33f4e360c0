"""``python -m mmnet.data.synth explore --out DIR [--behaviors shake,lift] [--objects-per-category 5] ...``"""

from __future__ import annotations

import argparse
import sys
import time

from mmnet.data.behaviors import behavior
from mmnet.data.synth.explore import ExploreSettings, generate
from mmnet.data.synth.objects import PROTOTYPES


def _explore(args: argparse.Namespace) -> None:
    names = [n.strip() for n in args.behaviors.split(",") if n.strip()] if args.behaviors else None
    behaviors = [behavior(n) for n in names] if names else None
    categories = (
        tuple(sorted(c.strip() for c in args.categories.split(",")))
        if args.categories
        else tuple(sorted(PROTOTYPES))
    )
    settings = ExploreSettings(
        seed=args.seed,
        objects_per_category=args.objects_per_category,
        trials=args.trials,
        categories=categories,
    )
    started = time.perf_counter()
    timings = generate(args.out, settings, behaviors, workers=args.workers, progress=not args.quiet)
    for name, seconds in timings.items():
        print(f"{name}: {seconds:.1f} s")
    if not timings:
        print(f"{args.out}: already complete for these behaviors and settings")
    print(f"total {time.perf_counter() - started:.1f} s -> {args.out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mmnet.data.synth", description=__doc__)
    sub = parser.add_subparsers(dest="dataset", required=True)
    explore = sub.add_parser("explore", help="CY101-layout exploration recordings (vision, audio, haptic)")
    explore.add_argument("--out", required=True, help="dataset root to write")
    explore.add_argument(
        "--behaviors", default="", help="comma-separated paper or folder names (default: all)"
    )
    explore.add_argument("--objects-per-category", type=int, default=5)
    explore.add_argument("--trials", type=int, default=5, help="executions per object and behavior")
    explore.add_argument("--categories", default="", help="comma-separated subset of the 20 categories")
    explore.add_argument("--seed", type=int, default=0)
    explore.add_argument("--workers", type=int, default=0, help="processes (default: one per core)")
    explore.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        _explore(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
