"""Anytime estimates while a behavior runs: fed in chunks of any sizes, a stream gives at each tenth of the
interaction what the report's truncation gives offline, its inputs are those of the whole recording, and
bad chunks are clear errors that leave the stream as it was."""

from __future__ import annotations

import json
import os
from pathlib import Path

import librosa
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from mmnet.data.cy101.inputs import RawRecording, from_arrays, read_streams
from mmnet.data.cy101.streaming import StreamingInputs, Timeline
from mmnet.predict import Predictor, predict_from_config
from mmnet.predict.stream import replay
from mmnet.run import train
from tests.configs import compose_train
from tests.processes import run_script
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

REPO = Path(__file__).resolve().parents[1]
TENTHS = [k / 10 for k in range(1, 11)]


@pytest.fixture(scope="module")
def run(tiny_root, tmp_path_factory) -> Path:
    """Two folds of a hold run on the tiny data."""
    tmp = tmp_path_factory.mktemp("stream")
    overrides = [*_tiny_overrides(tiny_root, tmp / "cache"), *SMALL_MODEL, "behavior=hold", "cv.folds=[0,1]"]
    train(compose_train(overrides), tmp / "hold")
    return tmp / "hold"


@pytest.fixture(scope="module")
def recording(run, tiny_root) -> tuple[Path, RawRecording]:
    folder = next(sorted((tiny_root / "rc_data").glob("*/trial_1/exec_1/hold")).__iter__())
    return folder, read_streams(folder, Predictor.load(run).preprocessing, ["vision", "audio", "haptic"])


def _chunks(raw: RawRecording, rng: np.random.Generator):
    """The recording cut into pieces of random sizes (empty ones too), each stream on its own schedule."""
    cuts = {}
    for name, n in (("frames", len(raw.frames)), ("audio", len(raw.audio)), ("torques", len(raw.torques))):
        inner = np.sort(
            rng.integers(0, n, size=max(2, n // {"frames": 3, "audio": 2000, "torques": 20}[name]))
        )
        cuts[name] = np.concatenate([[0], inner, [n]])
    for k in range(max(len(c) for c in cuts.values()) - 1):
        piece = {}
        for name, c in cuts.items():
            a, b = (c[min(k, len(c) - 1)], c[min(k + 1, len(c) - 1)])
            piece[name] = slice(a, b)
        yield {
            "frames": raw.frames[piece["frames"]],
            "audio": raw.audio[piece["audio"]],
            "torque_times_s": raw.torque_times_s[piece["torques"]],
            "torques": raw.torques[piece["torques"]],
        }


def _offline(predictor: Predictor, raw: RawRecording) -> np.ndarray:
    """``[10, C]``: the mean over the predictor's models of the report's truncated estimates."""
    probs = []
    for member, task in enumerate(predictor.tasks):
        inputs = predictor.inputs(raw, member=member)
        batch = {m: torch.from_numpy(x)[None] for m, x in inputs.items()}
        probs.append(task.probabilities(batch, TENTHS)[0].double().numpy())
    return np.mean(probs, axis=0)


@pytest.mark.parametrize("rate_hz", [None, 48000.0], ids=["44.1kHz", "48kHz-resampled"])
def test_the_stream_gives_the_offline_truncated_estimate_at_every_tenth(run, recording, rate_hz):
    predictor = Predictor.load(run, ensemble=True)  # two models, each with its own state and statistics
    raw = recording[1]
    if rate_hz:
        audio = librosa.resample(raw.audio, orig_sr=raw.audio_rate_hz, target_sr=rate_hz, res_type="soxr_hq")
        raw = RawRecording(raw.frames, audio, rate_hz, raw.torque_times_s, raw.torques)
    offline = _offline(predictor, raw)
    stream = predictor.stream(
        "hold", timeline=Timeline.of(raw, predictor.preprocessing), audio_rate_hz=rate_hz
    )
    reached, fractions = {}, []
    for chunk in _chunks(raw, np.random.default_rng(0)):
        estimate = stream.update(**chunk)
        if estimate is None:
            assert stream.fraction == 0
            continue
        fractions.append(estimate.fraction)
        assert estimate.fraction == stream.fraction
        for k, f in enumerate(TENTHS):
            if k not in reached and stream.fraction >= f:
                reached[k] = stream.estimate(f).prediction.probabilities
    assert np.all(np.diff(fractions) >= 0) and len(fractions) > 10
    # resampled audio: soxr's stream holds back its last 9 ms until the end, so the last tenth waits
    assert sorted(reached) == list(range(10 if not rate_hz else 9)), sorted(reached)
    for k, probs in reached.items():
        np.testing.assert_allclose(probs, offline[k], atol=1e-6, rtol=0, err_msg=f"at {TENTHS[k]:.0%}")
    whole = stream.finish()
    np.testing.assert_allclose(whole.probabilities, predictor.predict(raw).probabilities, atol=1e-12, rtol=0)
    np.testing.assert_allclose(whole.probabilities, offline[-1], atol=1e-6, rtol=0)


def test_the_final_steps_equal_the_whole_recordings_inputs(run, recording):
    predictor = Predictor.load(run)
    raw = recording[1]
    whole = from_arrays(raw, predictor.preprocessing, ["vision", "audio", "haptic"])
    inputs = StreamingInputs(
        predictor.preprocessing, ("vision", "audio", "haptic"), Timeline.of(raw, predictor.preprocessing)
    )
    seen = []
    for chunk in _chunks(raw, np.random.default_rng(1)):
        inputs.push(**chunk)
        final = inputs.available()
        seen.append(final)
        got = inputs.inputs(final)
        for m, x in got.items():
            expected = whole[m][: final[m]] if m == "vision" else whole[m][..., : final[m]]
            np.testing.assert_allclose(x, expected, atol=1e-4 if m == "audio" else 0, rtol=0, err_msg=m)
    assert seen[-1] == {m: x.shape[0 if m == "vision" else -1] for m, x in whole.items()}
    # audio is final last: a step waits for the mel frames after it (delta) and their windows
    assert any(s["audio"] < s["vision"] * 5 for s in seen)
    with pytest.raises(ValueError, match="not final yet"):
        StreamingInputs(
            predictor.preprocessing, ("audio",), Timeline.of(raw, predictor.preprocessing)
        ).inputs({"audio": 1})


def test_a_live_stream_lays_its_grid_over_the_nominal_length(run, recording):
    predictor = Predictor.load(run)
    raw = recording[1]
    stream = predictor.stream(duration_s=1.0)
    assert stream.timeline == Timeline(10, 44100, 1.0)
    estimates = [e for _, e in replay(stream, raw, update_s=0.05) if e is not None]
    assert estimates and all(0 < e.fraction <= 1 for e in estimates)
    assert estimates[-1].time_s == pytest.approx(estimates[-1].fraction * 1.0)
    assert all(e.kept["vision"] <= predictor.preprocessing.n_frames for e in estimates)


def test_bad_chunks_and_requests_are_clear_errors(run, recording):
    predictor = Predictor.load(run)
    raw = recording[1]
    stream = predictor.stream(timeline=Timeline.of(raw, predictor.preprocessing))
    stream.update(raw.frames[:3], raw.audio[:9000], raw.torque_times_s[:20], raw.torques[:20])
    before = dict(stream.inputs.available())
    with pytest.raises(ValueError, match=r"frames must be uint8 RGB \[N, H, W, 3\]"):
        stream.update(frames=raw.frames[3:4, :, :, 0], audio=raw.audio[9000:10000])
    with pytest.raises(ValueError, match="torque_times_s must increase, across chunks too"):
        stream.update(torque_times_s=raw.torque_times_s[10:12], torques=raw.torques[10:12])
    with pytest.raises(ValueError, match=r"torques must be \[M, 7\]"):
        stream.update(torque_times_s=raw.torque_times_s[20:22], torques=raw.torques[20:22, :3])
    with pytest.raises(ValueError, match="torques and torque_times_s come together"):
        stream.update(torques=raw.torques[20:22])
    with pytest.raises(ValueError, match="audio must be mono"):
        stream.update(audio=np.zeros((10, 2), np.float32))
    assert stream.inputs.available() == before  # nothing of a refused call was kept
    with pytest.raises(ValueError, match=r"fraction must be in \(0, "):
        stream.estimate(min(1.0, stream.fraction + 0.2))
    with pytest.raises(ValueError, match="a model of hold, not of shake"):
        predictor.stream("shake")
    with pytest.raises(ValueError, match="not trained with modality dropout"):
        predictor.stream(modalities=["vision", "audio"])
    with pytest.raises(ValueError, match="duration_s must be positive"):
        predictor.stream(duration_s=0)


def test_the_command_replays_a_recording_and_ends_with_the_whole_prediction(run, recording):
    folder = recording[0]
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    args = [f"checkpoint={run}", f"recording={folder}", "stream=true", "realtime=false", "known_length=true"]
    done = run_script(REPO / "predict.py", *args, "--json", cwd=REPO, env=env)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    fractions = [u["fraction"] for u in out["updates"]]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert all(u["latency_ms"] > 0 for u in out["updates"])
    assert out["latency_ms"]["p95"] >= out["latency_ms"]["p50"] > 0
    expected = Predictor.load(run).predict(folder)
    got = np.array([out["final"]["probabilities"][c] for c in expected.classes])
    np.testing.assert_allclose(got, expected.probabilities, atol=1e-6, rtol=0)
    table = run_script(REPO / "predict.py", *args, "update_s=0.2", cwd=REPO, env=env)
    assert table.returncode == 0, table.stderr
    assert "% seen" in table.stdout and "update latency: p50" in table.stdout
    two = OmegaConf.create({"checkpoint": [str(run), str(run)], "recording": str(folder), "stream": True})
    with pytest.raises(ValueError, match="stream=true replays one behavior's recording"):
        predict_from_config(two)
