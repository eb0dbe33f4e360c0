"""TT-GRU against a dense GRU at the paper's video shapes: input-map size and forward+backward time.

Shapes (Tatiya & Sinapov, ICRA 2019): a frame of 90 x 120 x 3 = 32,400 values factored [2, 90, 90, 2], hidden
1,296 = [6, 6, 6, 6], TT ranks [1, 4, 4, 4, 1]; the dense peer is ``torch.nn.GRU(32400, 1296)`` (cuDNN on
CUDA). Each model runs forward and backward over a ``[batch, frames, 32400]`` input (loss: sum of the last
state); the figure is the median over ``--repeats`` timed runs after ``--warmup`` untimed ones.

    python bench/ttgru.py [--device cpu|cuda|all] [--batch 5] [--frames 20] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch

from mmnet.models.encoders import TTGRU

IN_FACTORS = [2, 90, 90, 2]
HIDDEN_FACTORS = [6, 6, 6, 6]
RANKS = [1, 4, 4, 4, 1]
INPUT, HIDDEN = 32400, 1296


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--device", choices=["cpu", "cuda", "all"], default="all", help="all: cpu, and cuda if present"
    )
    parser.add_argument("--batch", type=int, default=5, help="recordings per batch (paper: 5)")
    parser.add_argument("--frames", type=int, default=20, help="video frames per recording (grasp: 20)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs; the median is reported")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs first")
    args = parser.parse_args(argv)
    for name in ("batch", "frames", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1")
    if args.warmup < 0:
        parser.error("--warmup must be >= 0")
    return args


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_forward_backward(
    model: torch.nn.Module, summary: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, args
) -> tuple[float, float]:
    """Median and minimum seconds of one forward+backward pass of ``summary(x).sum()``."""
    times = []
    for i in range(args.warmup + args.repeats):
        model.zero_grad(set_to_none=True)
        _sync(x.device)
        start = time.perf_counter()
        summary(x).sum().backward()
        _sync(x.device)
        if i >= args.warmup:
            times.append(time.perf_counter() - start)
    return statistics.median(times), min(times)


def bench_device(device: torch.device, args) -> None:
    torch.manual_seed(0)
    tt = TTGRU(IN_FACTORS, HIDDEN_FACTORS, RANKS).to(device)
    dense = torch.nn.GRU(INPUT, HIDDEN, batch_first=True).to(device)
    x = torch.randn(args.batch, args.frames, INPUT, device=device)
    rows = []
    for name, model, input_map, summary in [
        ("TT-GRU", tt, tt.input_map.num_parameters, tt),
        ("dense GRU", dense, dense.weight_ih_l0.numel(), lambda v: dense(v)[0][:, -1]),
    ]:
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        median, fastest = time_forward_backward(model, summary, x, args)
        peak = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
        total = sum(p.numel() for p in model.parameters())
        rows.append((name, input_map, total, median, fastest, peak))

    where = (
        torch.cuda.get_device_name(device) if device.type == "cuda" else f"{torch.get_num_threads()} threads"
    )
    shape = f"[{args.batch}, {args.frames}, {INPUT}]"
    print(f"\n{device.type} ({where}), torch {torch.__version__}")
    print(f"forward+backward over float32 {shape}, median of {args.repeats} after {args.warmup} warm-up")
    header = f"{'model':<10} {'input-map params':>17} {'all params':>12} {'median ms':>10} {'min ms':>9}"
    if device.type == "cuda":
        header += f" {'peak MiB':>9}"
    print(header)
    for name, input_map, total, median, fastest, peak in rows:
        line = f"{name:<10} {input_map:>17,} {total:>12,} {median * 1e3:>10.1f} {fastest * 1e3:>9.1f}"
        if peak is not None:
            line += f" {peak:>9.0f}"
        print(line)
    (_, tt_map, _, tt_time, _, _), (_, dense_map, _, dense_time, _, _) = rows
    print(f"input-map parameters, dense / TT: {dense_map / tt_map:,.0f}x")
    print(f"forward+backward time, dense / TT: {dense_time / tt_time:.2f}x")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    devices = ["cpu", "cuda"] if args.device == "all" else [args.device]
    if args.device == "all" and not torch.cuda.is_available():
        devices = ["cpu"]
    if "cuda" in devices and not torch.cuda.is_available():
        raise SystemExit("--device cuda: no CUDA device is available")
    for device in devices:
        bench_device(torch.device(device), args)


if __name__ == "__main__":
    main()
