"""What ``python predict.py`` does: classify a recording (a table or JSON), or replay it as a stream."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from omegaconf import ListConfig
from rich.console import Console

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.inputs import read_streams
from mmnet.data.cy101.streaming import Timeline
from mmnet.predict.prediction import Prediction, combine
from mmnet.predict.predictor import Predictor
from mmnet.predict.stream import replay


def predict_from_config(cfg) -> dict:
    """What ``python predict.py`` does: load the checkpoint(s), classify the recording, print a table (or
    JSON with ``cfg.json``); returns the JSON's dict."""
    checkpoints = list(cfg.checkpoint) if isinstance(cfg.checkpoint, ListConfig | list) else [cfg.checkpoint]
    if cfg.stream and len(checkpoints) > 1:
        raise ValueError("stream=true replays one behavior's recording: give one checkpoint or run folder")
    predictors = [Predictor.load(c, cfg.ensemble, cfg.device) for c in checkpoints]
    if cfg.stream:
        return stream_from_config(cfg, predictors[0])
    several = len(predictors) > 1
    predictions = [
        p.predict(_behavior_folder(cfg.recording, p, several), cfg.allow_missing) for p in predictors
    ]
    result = combine(predictions) if len(predictions) > 1 else predictions[0]
    out = result.as_dict(cfg.top_k) | {"checkpoints": [p.where for p in predictors]}
    if cfg.json:
        print(json.dumps(out, indent=2))
    else:
        _print_table(result, predictors, cfg.top_k)
    return out


def _behavior_folder(recording: str | Path, predictor: Predictor, several: bool = False) -> Path:
    """The execution folder of the predictor's behavior: its subfolder of ``recording`` (an ``exec_<k>``
    folder holding every behavior) with ``several`` predictors or where it exists, else ``recording``."""
    recording = Path(recording)
    inside = recording / behavior(predictor.behavior).folder
    return inside if several or inside.is_dir() else recording


def _print_table(result: Prediction, predictors: Sequence[Predictor], k: int) -> None:
    from rich.table import Table

    table = Table(caption=f"modalities used: {', '.join(result.modalities)}")
    table.add_column("rank", justify="right")
    table.add_column("category")
    table.add_column("probability", justify="right")
    for rank, (name, p) in enumerate(result.top(k), start=1):
        table.add_row(str(rank), name, f"{p:.3f}")
    console = Console(soft_wrap=True)  # paths whole, not broken at the terminal's width
    for predictor in predictors:
        what = "ensemble of " if len(predictor.where) > 1 else ""
        console.print(f"{predictor.behavior}: {what}{', '.join(predictor.where)}")
    console.print(f"recording: {result.source}")
    console.print(table)


def stream_from_config(cfg, predictor: Predictor) -> dict:
    """``predict.py stream=true``: replay the recording (`mmnet.predict.stream.replay`), print the estimate
    and latency of each update, then the whole recording's prediction and the latencies' p50 and p95."""
    recording = _behavior_folder(cfg.recording, predictor)
    streams = read_streams(recording, predictor.preprocessing, predictor.modalities)
    timeline = Timeline.of(streams, predictor.preprocessing) if cfg.known_length else None
    stream = predictor.stream(duration_s=cfg.duration_s, timeline=timeline)
    console = Console(quiet=cfg.json, soft_wrap=True)
    console.print(
        f"{predictor.behavior}: {', '.join(predictor.where)}; replaying {recording} every "
        f"{cfg.update_s * 1e3:.0f} ms{' at its real rate' if cfg.realtime else ''}, over "
        f"{stream.timeline.duration_s:.2f} s ({'its own length' if cfg.known_length else 'expected'})"
    )
    updates = []
    for t, estimate in replay(stream, streams, cfg.update_s, cfg.realtime):
        if estimate is None:
            console.print(f"{t:6.2f} s  waiting for every stream's first step")
            continue
        top = "  ".join(f"{name} {p:.3f}" for name, p in estimate.prediction.top(min(cfg.top_k, 3)))
        console.print(
            f"{t:6.2f} s  {estimate.fraction:6.1%} seen  {top}  ({estimate.latency_s * 1e3:.1f} ms)"
        )
        updates.append(
            {
                "time_s": t,
                "fraction": estimate.fraction,
                "top": [{"class": c, "probability": p} for c, p in estimate.prediction.top(cfg.top_k)],
                "latency_ms": estimate.latency_s * 1e3,
            }
        )
    final = replace(stream.finish(cfg.allow_missing), source=str(recording))
    latencies = np.array([u["latency_ms"] for u in updates])
    summary = {"p50": float(np.percentile(latencies, 50)), "p95": float(np.percentile(latencies, 95))}
    out = {"updates": updates, "final": final.as_dict(cfg.top_k), "latency_ms": summary}
    if cfg.json:
        print(json.dumps(out, indent=2))
    else:
        _print_table(final, [predictor], cfg.top_k)
        console.print(f"update latency: p50 {summary['p50']:.1f} ms, p95 {summary['p95']:.1f} ms")
    return out
