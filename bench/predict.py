"""Time to classify one recording from a checkpoint: reading and preprocessing, the model, the whole call,
one recording at a time against a batch of them (the peer), the model as eager PyTorch against its
exports run by onnxruntime and TorchScript (`mmnet.export`), and the latency of a stream's updates
(`Predictor.stream`, 100 ms of the recording per update) beside the offline prediction of the same
recordings, in one run.

    python bench/predict.py [--checkpoint RUN_DIR_OR_FILE] [--recordings 20] [--threads N]

The checkpoint defaults to the newest main-job run (``outputs/categorize/cy101_synth/fusion/shake/``);
the recordings are that fold's test recordings, read from the run's data root (``.hydra/config.yaml``).
Each piece is timed per recording over ``--recordings`` recordings after one warm-up; p50 and p95 are
printed.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from mmnet.data.cy101.inputs import read_streams
from mmnet.predict import Predictor
from mmnet.predict.stream import replay

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="a run folder or a checkpoint file")
    parser.add_argument("--recordings", type=int, default=20, help="test recordings timed")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    return parser.parse_args(argv)


def newest_run() -> Path:
    runs = sorted(ROOT.glob("outputs/categorize/cy101_synth/fusion/shake/*/results.json"))
    if not runs:
        raise SystemExit("no main-job run under outputs/: run `make train` first, or pass --checkpoint")
    return runs[-1].parent


def percentiles(seconds: list[float]) -> tuple[float, float]:
    """p50 and p95 in milliseconds."""
    ms = np.asarray(seconds) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 95))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    run = args.checkpoint or newest_run()
    run_dir = run if run.is_dir() else run.parents[2]
    start = time.perf_counter()
    predictor = Predictor.load(run)
    load_s = time.perf_counter() - start
    data_root = Path(OmegaConf.load(run_dir / ".hydra" / "config.yaml").data.root)
    if not data_root.is_absolute():  # relative to where train.py ran: the repository
        data_root = ROOT / data_root
    fold = Path(predictor.where[0]).parents[1]
    ids = torch.load(fold / "predictions.pt", weights_only=False)["recording_ids"][: args.recordings + 1]
    folders = [data_root / "rc_data" / i for i in ids]

    read, model, whole = [], [], []
    for k, folder in enumerate(folders):
        t0 = time.perf_counter()
        raw = predictor.raw_inputs(folder)
        t1 = time.perf_counter()
        predictor.probabilities({m: x[None] for m, x in raw.items()}, list(raw))
        t2 = time.perf_counter()
        predictor.predict(folder)
        t3 = time.perf_counter()
        if k:  # the first is the warm-up
            read.append(t1 - t0)
            model.append(t2 - t1)
            whole.append(t3 - t2)
    start = time.perf_counter()
    predictor.predict_batch(folders[1:])
    batch_s = (time.perf_counter() - start) / len(folders[1:])

    n = len(whole)
    threads = torch.get_num_threads()
    print(f"\n{predictor.behavior}: {', '.join(predictor.where)}; {n} recordings, {threads} thread(s)")
    print(f"load the checkpoint: {load_s * 1e3:.0f} ms")
    print(f"{'per recording':<44} {'p50 ms':>8} {'p95 ms':>8}")
    for name, seconds in (
        ("read + preprocess (features, one folder)", read),
        ("model (one recording, eager PyTorch)", model),
        ("predict(folder): the whole call", whole),
    ):
        p50, p95 = percentiles(seconds)
        print(f"{name:<44} {p50:>8.1f} {p95:>8.1f}")
    print(f"{'predict_batch of all, per recording (peer)':<44} {batch_s * 1e3:>8.1f}")
    print(f"one at a time / batched: {statistics.mean(whole) / batch_s:.2f}x")
    exported_model_times(predictor, [predictor.raw_inputs(f) for f in folders[1:]], model)
    stream_times(predictor, folders)


def exported_model_times(predictor: Predictor, raws: list[dict], eager: list[float]) -> None:
    """The model on one recording: eager PyTorch (``eager``, measured above) against onnxruntime and the
    TorchScript export, p50 over the same recordings."""
    import onnxruntime

    from mmnet.export import export

    with tempfile.TemporaryDirectory() as tmp:
        onnx_path = export(predictor.where[0], "onnx", Path(tmp) / "m.onnx")
        script = torch.jit.load(str(export(predictor.where[0], "torchscript", Path(tmp) / "m.pt")))
        session = onnxruntime.InferenceSession(str(onnx_path))
        times = {"onnxruntime": [], "TorchScript": []}
        for raw in [raws[0], *raws]:  # the first is the warm-up
            arrays = [raw[m][None] for m in predictor.modalities]
            t0 = time.perf_counter()
            session.run(None, dict(zip(predictor.modalities, arrays, strict=True)))
            t1 = time.perf_counter()
            with torch.no_grad():
                script(*[torch.from_numpy(a) for a in arrays])
            t2 = time.perf_counter()
            times["onnxruntime"].append(t1 - t0)
            times["TorchScript"].append(t2 - t1)
    eager_p50 = percentiles(eager)[0]
    print(f"\n{'model on one recording':<44} {'p50 ms':>8} {'vs eager':>9}")
    print(f"{'eager PyTorch':<44} {eager_p50:>8.1f} {1.0:>8.2f}x")
    for name, seconds in times.items():
        p50 = percentiles(seconds[1:])[0]
        print(f"{name:<44} {p50:>8.1f} {eager_p50 / p50:>8.2f}x")


def stream_times(predictor: Predictor, folders: list[Path], update_s: float = 0.1) -> None:
    """Each recording replayed through a stream laid over the behavior's nominal length (as on the robot),
    ``update_s`` per update as fast as they run: p50 and p95 over every update of every recording, beside
    `Predictor.predict` of the same decoded streams (the offline per-recording time)."""
    updates, offline = [], []
    for k, folder in enumerate(folders):
        streams = read_streams(folder, predictor.preprocessing, predictor.modalities)
        latencies = [e.latency_s for _, e in replay(predictor.stream(), streams, update_s) if e is not None]
        start = time.perf_counter()
        predictor.predict(streams)
        if k:  # the first is the warm-up
            updates += latencies
            offline.append(time.perf_counter() - start)
    u50, u95 = percentiles(updates)
    o50, o95 = percentiles(offline)
    print(f"\n{'stream, ' + str(int(update_s * 1e3)) + ' ms per update':<44} {'p50 ms':>8} {'p95 ms':>8}")
    print(f"{f'one update ({len(updates)} updates)':<44} {u50:>8.1f} {u95:>8.1f}")
    print(f"{'predict(streams) of the whole recording':<44} {o50:>8.1f} {o95:>8.1f}")
    print(f"update p95 / offline p50: {u95 / o50:.2f}x; target: update p95 <= 20 ms")


if __name__ == "__main__":
    main()
