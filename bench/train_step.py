"""Where a categorization fold's time goes: each piece timed alone, then the whole fold as its peer.

On the configured behavior's cached features (the main job's by default: ``model=fusion behavior=shake``)
and fold 0, it times, as medians over ``--repeats`` runs after one warm-up:

- loading the feature cache and building the fold's datamodule (normalisers fitted on training rows);
- one epoch of the training loader alone (batching and normalisation, no model);
- the whole training step (forward, cross-entropy, backward, Adam) with glibc's default allocator (the
  peer), before freed memory is kept for reuse as in a run (`mmnet.tasks.allocator`);
- each modality encoder's forward and backward on one training batch, then the whole training step
  in float32 and under bfloat16 autocast, with the tasks' fused
  Adam against the per-parameter loop (and the Adam step alone, both ways), and with the convolutions
  that train by FFT or channels-last computed directly in the default layout (the audio encoder and
  the step), and with the TT-GRU's recurrence and its input map's first two cores differentiated
  by autograd instead of their written backwards (`mmnet.models.gru`, `mmnet.models.tt`; the vision
  encoder and the step, each pair timed in alternating rounds);
- one pass over the validation objects (eval mode, no gradient);
- the test predictions over interaction time (``eval.time_steps`` truncations, one pass each, the
  vision TT-GRU's frames and the audio CNN's first convolution computed once for every cut, the
  haptic CNN's cuts in one batch), against
  the truncations of a batch stacked into one pass and against one pass per truncation through the
  whole encoders;
- writing one checkpoint;
- with ``--compile``, each encoder's forward and backward under ``torch.compile`` (inductor, a fresh
  cache, so its compile time is what a new process pays) as a peer, with that compile time;

then one real fold (`mmnet.tasks.trainer.fit_and_select` and the test predictions, into a temporary
folder), and prints each piece's estimated share of that fold (a training step times the epochs' steps,
a validation pass per epoch plus the sanity check, ...). The rest is what Lightning, TensorBoard and
start-up cost around them.

    python bench/train_step.py [--threads N] [--repeats 10] [--no-fold] [--compile] [OVERRIDE ...]

Overrides are the train config's (``behavior=drop``, ``model=audio``, ``data.batch_size=10``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir

import mmnet.config  # noqa: F401  (registers the schemas)
import mmnet.models.gru
import mmnet.models.tt
from mmnet.data.cy101.datamodule import ExplorationDataModule
from mmnet.data.cy101.prepare import fold_features, load_features
from mmnet.tasks.allocator import reuse_freed_memory
from mmnet.tasks.categorize.job import CategorizeJob
from mmnet.tasks.categorize.task import CategorizeTask, truncate
from mmnet.tasks.folds import model_options

CONF = Path(__file__).resolve().parents[1] / "conf"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--repeats", type=int, default=10, help="timed runs per piece; the median is shown")
    parser.add_argument("--no-fold", action="store_true", help="skip the real fold (the peer)")
    parser.add_argument(
        "--compile", action="store_true", help="also time each encoder under torch.compile (minutes)"
    )
    parser.add_argument("overrides", nargs="*", help="train config overrides")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.threads is not None and args.threads < 1:
        parser.error("--threads must be >= 1")
    return args


def median_seconds(work: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``work()`` over ``repeats`` runs after one untimed warm-up."""
    work()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def alternating_medians(
    work: Callable[[], object],
    peer: Callable[[], contextlib.AbstractContextManager],
    repeats: int,
    rounds: int = 5,
) -> tuple[float, float]:
    """Medians of ``work()`` as it is and inside ``peer()``, over ``rounds`` rounds that time each in
    turn (`median_seconds` of ``repeats`` runs): this host's speed drifts by up to a third within
    minutes, which pieces timed one after the other would read as a difference between them."""
    own, other = [], []
    for _ in range(rounds):
        own.append(median_seconds(work, repeats))
        with peer():
            other.append(median_seconds(work, repeats))
    return statistics.median(own), statistics.median(other)


def once(work: Callable[[], object]) -> tuple[float, object]:
    start = time.perf_counter()
    out = work()
    return time.perf_counter() - start, out


def _task(cfg, datamodule: ExplorationDataModule, modalities: list[str]) -> CategorizeTask:
    options = model_options(cfg) | {"modalities": modalities}
    options.pop("schedule", None)
    return CategorizeTask(datamodule.spec, options, lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)


def _step(task: CategorizeTask, optimizer: torch.optim.Optimizer, batch: dict, bf16: bool) -> None:
    optimizer.zero_grad(set_to_none=True)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        loss = F.cross_entropy(task(batch), batch["label"])
    loss.backward()
    optimizer.step()


@contextlib.contextmanager
def _autograd_backwards():
    """The peer of the written backwards: the GRU recurrence step by step and the first two TT cores
    through autograd, with the same forward operations."""

    def first_two_cores(x, first, second, layer):
        return layer._contract_from(layer._first_step(x), 1, 2)

    written = mmnet.models.gru._Recurrence.apply, mmnet.models.tt._FirstTwoCores.apply
    mmnet.models.gru._Recurrence.apply = mmnet.models.gru.gru_steps
    mmnet.models.tt._FirstTwoCores.apply = first_two_cores
    try:
        yield
    finally:
        mmnet.models.gru._Recurrence.apply, mmnet.models.tt._FirstTwoCores.apply = written


def _compiled_encoders(
    task: CategorizeTask, batch: dict, modalities: list[str], repeats: int
) -> dict[str, tuple[float, float]]:
    """Per modality, the seconds ``torch.compile`` of its encoder took to compile (its first forward and
    backward, in a fresh inductor cache) and the median seconds of a forward and backward after."""
    timings = {}
    before = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = cache  # inductor reads it at each cache lookup
        try:
            for m in modalities:
                encoder = torch.compile(task.model.encoders[m])
                compile_s, _ = once(lambda e=encoder, x=batch[m]: e(x).sum().backward())
                seconds = median_seconds(lambda e=encoder, x=batch[m]: e(x).sum().backward(), repeats)
                timings[m] = compile_s, seconds
        finally:  # not left pointing at the deleted folder
            if before is None:
                os.environ.pop("TORCHINDUCTOR_CACHE_DIR", None)
            else:
                os.environ["TORCHINDUCTOR_CACHE_DIR"] = before
    return timings


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["progress=false", *args.overrides])
    rows: list[tuple[str, float, float | None]] = []  # piece, seconds each, seconds per fold (estimated)

    load_s, (_, _, features) = once(lambda: load_features(cfg))
    fold = fold_features(cfg, features)[0]
    modalities = [m for m in cfg.model.modalities if m in features.arrays]

    def build() -> ExplorationDataModule:
        dm = ExplorationDataModule(
            features, fold, batch_size=cfg.data.batch_size, seed=cfg.seed, modalities=modalities
        )
        dm.setup()
        return dm

    datamodule_s, datamodule = once(build)
    rows += [("feature cache load", load_s, None), ("fold datamodule (normalisers)", datamodule_s, None)]
    train_loader = datamodule.train_dataloader()
    steps = len(train_loader)
    epochs = int(cfg.trainer.max_epochs)
    loader_s = median_seconds(lambda: sum(1 for _ in train_loader), max(1, args.repeats // 5))
    rows.append((f"training loader, one epoch ({steps} batches)", loader_s, loader_s * epochs))

    batch = next(iter(train_loader))
    task = _task(cfg, datamodule, modalities)
    task.train()
    optimizer = task.configure_optimizers()  # fused Adam (mmnet.tasks.base.adam)
    step_default_allocator = median_seconds(lambda: _step(task, optimizer, batch, bf16=False), args.repeats)
    if not reuse_freed_memory():
        print("note: no glibc mallopt here; every figure below is with the default allocator")
    for m in modalities:
        encoder = task.model.encoders[m]
        rows.append(
            (
                f"{m} encoder forward+backward",
                median_seconds(lambda e=encoder, m=m: e(batch[m]).sum().backward(), args.repeats),
                None,
            )
        )
    compiled = _compiled_encoders(task, batch, modalities, args.repeats) if args.compile else {}
    for m, (compile_s, seconds) in compiled.items():
        rows.append((f"  {m} encoder under torch.compile (peer; compiling {compile_s:.0f} s)", seconds, None))
    loop = torch.optim.Adam(task.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    step32 = median_seconds(lambda: _step(task, optimizer, batch, bf16=False), args.repeats)
    # the peer of the convolutions that train by FFT or channels-last (mmnet.models.encoders._SameConv2d)
    faster = {m: m.with_grad for m in task.modules() if getattr(m, "with_grad", "direct") != "direct"}
    for m in faster:
        m.with_grad = "direct"
    default_layout = {
        m: median_seconds(lambda e=task.model.encoders[m], x=batch[m]: e(x).sum().backward(), args.repeats)
        for m in modalities
        if any(c in faster for c in task.model.encoders[m].modules())
    }
    step_default_layout = median_seconds(lambda: _step(task, optimizer, batch, bf16=False), args.repeats)
    for m, way in faster.items():
        m.with_grad = way
    written = None  # the vision encoder's and the step's medians, with the written backwards and without
    if "vision" in modalities:
        vision = task.model.encoders["vision"]
        written = (
            alternating_medians(
                lambda: vision(batch["vision"]).sum().backward(), _autograd_backwards, args.repeats
            ),
            alternating_medians(
                lambda: _step(task, optimizer, batch, bf16=False), _autograd_backwards, args.repeats
            ),
        )
    step_loop = median_seconds(lambda: _step(task, loop, batch, bf16=False), args.repeats)
    step16 = median_seconds(lambda: _step(task, optimizer, batch, bf16=True), args.repeats)
    for p in task.parameters():
        p.grad = torch.randn_like(p)
    adam_fused = median_seconds(optimizer.step, args.repeats)
    adam_loop = median_seconds(loop.step, args.repeats)
    rows.append(("training step, float32, fused Adam", step32, step32 * steps * epochs))
    rows.append(("  the same with glibc's default allocator (peer)", step_default_allocator, None))
    for name, seconds in default_layout.items():
        rows.append((f"  {name} encoder forward+backward, direct NCHW convolutions (peer)", seconds, None))
    if default_layout:
        rows.append(("  the step, every convolution direct NCHW (peer)", step_default_layout, None))
    if written is not None:
        (vision_own, vision_autograd), (step_own, step_autograd) = written
        rows.append(("  alternating: vision encoder fwd+bwd, written backwards", vision_own, None))
        rows.append(("  alternating: the same, all by autograd (peer)", vision_autograd, None))
        rows.append(("  alternating: the step, written backwards", step_own, None))
        rows.append(("  alternating: the step, vision all by autograd (peer)", step_autograd, None))
    rows.append(("  the same with the per-parameter Adam loop (peer)", step_loop, None))
    rows.append(("  Adam step alone, fused", adam_fused, None))
    rows.append(("  Adam step alone, per-parameter loop (peer)", adam_loop, None))
    rows.append(("training step, bfloat16 autocast, fused Adam", step16, None))

    task.eval()
    val_loader = datamodule.val_dataloader()

    def validate() -> None:
        with torch.no_grad():
            for b in val_loader:
                task(b)

    val_s = median_seconds(validate, max(1, args.repeats // 5))
    rows.append((f"validation pass ({len(val_loader)} batches)", val_s, val_s * (epochs + 1)))
    fractions = [float(f) for f in np.linspace(0.1, 1.0, cfg.eval.time_steps)]
    test_loader = datamodule.test_dataloader()

    def predict() -> None:  # what the fold does: one pass per truncation
        for b in test_loader:
            task.probabilities(b, fractions)

    def predict_stacked() -> None:  # the peer: the truncations of a batch stacked into one pass
        for b in test_loader:
            task.probabilities(b, fractions, max_rows=len(fractions) * len(b["label"]))

    def predict_unshared() -> None:  # the peer: each cut through the whole encoders
        with torch.no_grad():
            for b in test_loader:
                for f in fractions:
                    task(truncate(b, f)).softmax(dim=-1)

    predict_s = median_seconds(predict, max(1, args.repeats // 5))
    stacked_s = median_seconds(predict_stacked, max(1, args.repeats // 5))
    unshared_s = median_seconds(predict_unshared, max(1, args.repeats // 5))
    rows.append((f"test predictions over time, {len(fractions)} truncations", predict_s, predict_s))
    rows.append(("  the same, the truncations stacked in one pass (peer)", stacked_s, None))
    rows.append(("  the same, no encoder work shared among the cuts (peer)", unshared_s, None))
    with tempfile.TemporaryDirectory() as tmp:
        save_s = median_seconds(lambda: torch.save(task.state_dict(), Path(tmp) / "x.ckpt"), args.repeats)
    rows.append(("checkpoint write", save_s, save_s * 2 * epochs))

    fold_s = None
    if not args.no_fold:
        job = CategorizeJob(cfg)
        with tempfile.TemporaryDirectory() as tmp:
            job.prepare(Path(tmp))
            fold_s, _ = once(lambda: job.run_fold(fold.index, Path(tmp) / "fold0"))

    print(
        f"\n{cfg.model.name} on {cfg.behavior.name}, fold 0: batch {cfg.data.batch_size}, {steps} steps x "
        f"{epochs} epochs, torch {torch.__version__}, {torch.get_num_threads()} thread(s)"
    )
    print(f"{'piece':<56} {'each ms':>10} {'per fold s':>11} {'share':>7}")
    for name, each, per_fold in rows:
        share = f"{100 * per_fold / fold_s:6.1f}%" if per_fold is not None and fold_s else ""
        fold_cell = f"{per_fold:11.1f}" if per_fold is not None else ""
        print(f"{name:<56} {each * 1e3:>10.1f} {fold_cell:>11} {share:>7}")
    print(f"bfloat16 / float32 training step: {step16 / step32:.2f}x")
    print(
        "training step, glibc's default allocator / freed memory reused: "
        f"{step_default_allocator / step32:.2f}x"
    )
    print(f"training step, Adam loop / fused: {step_loop / step32:.2f}x")
    if written is not None:
        print(
            "vision encoder forward+backward, all by autograd / written backwards (alternating): "
            f"{vision_autograd / vision_own:.2f}x"
        )
        print(
            "training step, the vision encoder all by autograd / written backwards (alternating): "
            f"{step_autograd / step_own:.2f}x"
        )
    if default_layout:
        print(
            "training step, every convolution direct NCHW / FFT and channels-last: "
            f"{step_default_layout / step32:.2f}x"
        )
    print(f"Adam step alone, loop / fused: {adam_loop / adam_fused:.2f}x")
    for m, (_, seconds) in compiled.items():
        eager = next(each for name, each, _ in rows if name == f"{m} encoder forward+backward")
        print(f"{m} encoder forward+backward, torch.compile / eager: {seconds / eager:.2f}x")
    print(f"predictions over time, stacked / one pass per truncation: {stacked_s / predict_s:.2f}x")
    print(f"predictions over time, no encoder work shared / shared: {unshared_s / predict_s:.2f}x")
    if fold_s:
        accounted = sum(p for _, _, p in rows if p is not None)
        print(f"one real fold (fit, select, test, predictions): {fold_s:.1f} s")
        print(f"accounted for by the pieces above: {accounted:.1f} s ({100 * accounted / fold_s:.0f}%)")


if __name__ == "__main__":
    main()
