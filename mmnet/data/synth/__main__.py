"""``python -m mmnet.data.synth explore --out DIR [--behaviors shake,lift] [--objects-per-category 5] ...``

``python -m mmnet.data.synth cereal --out DIR [--subjects 8] [--recordings-per-subject 6] [--seed 0]``

``python -m mmnet.data.synth bottles --out DIR [--trials 20] [--seed 0] [--contents pill,..] [--actions ..]``

``python -m mmnet.data.synth scenes --out DIR [--scenes 180] [--seed 0]``
"""

from __future__ import annotations

import argparse
import sys
import time

from mmnet.data.bottles.layout import ACTIONS
from mmnet.data.bottles.synth.generate import BottleSettings
from mmnet.data.bottles.synth.generate import generate as generate_bottles
from mmnet.data.cereal.synth.generate import CerealSettings
from mmnet.data.cereal.synth.generate import generate as generate_cereal
from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.synth.generate import ExploreSettings, generate
from mmnet.data.cy101.synth.objects import PROTOTYPES
from mmnet.data.medicines import CONTENTS
from mmnet.data.scenes.layout import load_scenes
from mmnet.data.scenes.synth.generate import SceneSettings
from mmnet.data.scenes.synth.generate import generate as generate_scenes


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


def _cereal(args: argparse.Namespace) -> None:
    settings = CerealSettings(
        seed=args.seed, subjects=args.subjects, recordings_per_subject=args.recordings_per_subject
    )
    started = time.perf_counter()
    written = generate_cereal(args.out, settings, workers=args.workers, progress=not args.quiet)
    if written:
        print(f"{len(written)} recordings written")
    else:
        print(f"{args.out}: already complete for these settings")
    print(f"total {time.perf_counter() - started:.1f} s -> {args.out}")


def _names(text: str, default: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip()) or default


def _bottles(args: argparse.Namespace) -> None:
    settings = BottleSettings(
        seed=args.seed,
        trials=args.trials,
        contents=_names(args.contents, CONTENTS),
        actions=_names(args.actions, ACTIONS),
    )
    started = time.perf_counter()
    written = generate_bottles(args.out, settings, workers=args.workers, progress=not args.quiet)
    if written:
        print(f"{len(written)} clips written")
    else:
        print(f"{args.out}: already complete for these settings")
    print(f"total {time.perf_counter() - started:.1f} s -> {args.out}")


def _scenes(args: argparse.Namespace) -> None:
    settings = SceneSettings(seed=args.seed, scenes=args.scenes)
    started = time.perf_counter()
    written = generate_scenes(args.out, settings, workers=args.workers, progress=not args.quiet)
    scenes, instructions, _ = load_scenes(args.out)
    if written:
        new = sum(file.endswith(".json") for file in written)
        sound = sum(i.sound for i in instructions) / max(len(instructions), 1)
        print(f"{new} scenes written; {len(instructions)} instructions about {len(scenes)} scenes")
        print(f"{sound:.0%} of the instructions need sound (the bottle's content or weight)")
    else:
        print(f"{args.out}: already complete for these settings")
    print(f"total {time.perf_counter() - started:.1f} s -> {args.out}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mmnet.data.synth",
        description=__doc__.replace("``", ""),  # the docstring's literals, as plain command lines
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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
    cereal = sub.add_parser(
        "cereal", help="'making cereal' recordings (4-channel audio, object poses, labels)"
    )
    cereal.add_argument("--out", required=True, help="dataset root to write")
    cereal.add_argument("--subjects", type=int, default=8)
    cereal.add_argument("--recordings-per-subject", type=int, default=6)
    cereal.add_argument("--seed", type=int, default=0)
    cereal.add_argument("--workers", type=int, default=0, help="processes (default: one per core)")
    cereal.add_argument("--quiet", action="store_true", help="no progress bar")
    bottles = sub.add_parser("bottles", help="medicine bottles: 6 s clips of 4 actions per content and fill")
    bottles.add_argument("--out", required=True, help="dataset root to write")
    bottles.add_argument("--trials", type=int, default=20, help="executions per bottle and action")
    bottles.add_argument("--seed", type=int, default=0)
    bottles.add_argument("--contents", default="", help="comma-separated subset of the 12 contents")
    bottles.add_argument("--actions", default="", help="comma-separated subset of yaw, roll, pitch, shake")
    bottles.add_argument("--workers", type=int, default=0, help="processes (default: one per core)")
    bottles.add_argument("--quiet", action="store_true", help="no progress bar")
    scenes = sub.add_parser("scenes", help="sorting scenes: table images from above, boxes, instructions")
    scenes.add_argument("--out", required=True, help="dataset root to write")
    scenes.add_argument("--scenes", type=int, default=180)
    scenes.add_argument("--seed", type=int, default=0)
    scenes.add_argument("--workers", type=int, default=0, help="processes (default: one per core)")
    scenes.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        {"explore": _explore, "cereal": _cereal, "bottles": _bottles, "scenes": _scenes}[args.dataset](args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
