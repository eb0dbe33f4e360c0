"""Predicting from a checkpoint alone: the run's own test probabilities again, from folders or arrays, from
a run folder (best fold or ensemble), behaviors combined, and every bad input a clear one-line error."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mmnet.data.cy101.inputs import RawRecording
from mmnet.data.cy101.layout import read_audio, read_frame, read_torques
from mmnet.data.problems import DatasetError
from mmnet.predict import Predictor, combine, load_task
from mmnet.run import train
from tests.configs import compose_train
from tests.processes import run_script
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def runs(tiny_root, tmp_path_factory) -> dict[str, Path]:
    """Two folds each of a hold and a tap run on the tiny data (the data and its cache left untouched)."""
    tmp = tmp_path_factory.mktemp("predict")
    out = {}
    for b in ("hold", "tap"):
        overrides = [
            *_tiny_overrides(tiny_root, tmp / "cache"),
            *SMALL_MODEL,
            f"behavior={b}",
            "cv.folds=[0,1]",
        ]
        train(compose_train(overrides), tmp / b)
        out[b] = tmp / b
    return out


def _folder(root: Path, recording_id: str) -> Path:
    return root / "rc_data" / recording_id


def test_predict_gives_the_runs_own_test_probabilities(runs, tiny_root):
    saved = torch.load(runs["hold"] / "fold0" / "predictions.pt", weights_only=False)
    predictor = Predictor.from_checkpoint(runs["hold"] / "fold0" / "checkpoints" / "best.ckpt")
    assert predictor.behavior == "hold" and list(predictor.classes) == saved["classes"]
    folders = [_folder(tiny_root, i) for i in saved["recording_ids"]]
    predictions = predictor.predict_batch(folders)
    got = np.stack([p.probabilities for p in predictions])
    np.testing.assert_allclose(got, saved["probs"].double().numpy(), atol=1e-5, rtol=0)
    one = predictor.predict(folders[0])
    np.testing.assert_allclose(one.probabilities, got[0], atol=1e-6, rtol=0)
    assert one.modalities == ("vision", "audio", "haptic") and one.top(2)[0][0] == one.label
    assert sum(p for _, p in one.top(len(one.classes))) == pytest.approx(1.0)


def test_arrays_give_the_inputs_a_folder_gives(runs, tiny_root):
    predictor = Predictor.from_checkpoint(runs["hold"] / "fold0" / "checkpoints" / "best.ckpt")
    folder = _folder(tiny_root, "ball_base/trial_1/exec_1/hold")
    vision = next(tiny_root.glob("vision_data_part*/ball_base/trial_1/exec_1/hold"))
    samples, rate = read_audio(next((folder / "hearing").glob("*.wav")))
    times, torques = read_torques(folder / "proprioception" / "ttrq0.txt")
    frames = np.stack([read_frame(p) for p in sorted(vision.glob("*.jpg"))])
    raw = RawRecording(frames, samples, rate, times, torques)
    from_folder, from_arrays = predictor.inputs(folder), predictor.inputs(raw)
    assert from_arrays.keys() == from_folder.keys() == {"vision", "audio", "haptic"}
    np.testing.assert_array_equal(from_arrays["audio"], from_folder["audio"])
    np.testing.assert_array_equal(from_arrays["haptic"], from_folder["haptic"])
    # a folder's JPEGs are decoded at half size on the way down (read_frame): a pixel level or two apart
    diff = np.abs(from_arrays["vision"].astype(int) - from_folder["vision"].astype(int))
    assert diff.mean() < 1.5 and from_arrays["vision"].shape == from_folder["vision"].shape
    assert predictor.predict(raw).source == "arrays"


def test_a_run_folder_gives_its_best_fold_or_the_mean_of_its_folds(runs, tiny_root):
    folder = next(p for p in sorted((tiny_root / "rc_data").glob("*/trial_1/exec_1/hold")))
    val = [
        json.loads((runs["hold"] / f"fold{k}" / "metrics.json").read_text())["val_accuracy"] for k in (0, 1)
    ]
    best = Predictor.load(runs["hold"])
    assert best.where == [str(runs["hold"] / f"fold{int(np.argmax(val))}" / "checkpoints" / "best.ckpt")]
    ensemble = Predictor.load(runs["hold"], ensemble=True)
    singles = [
        Predictor.from_checkpoint(runs["hold"] / f"fold{k}" / "checkpoints" / "best.ckpt") for k in (0, 1)
    ]
    expected = np.mean([p.predict(folder).probabilities for p in singles], axis=0)
    np.testing.assert_allclose(ensemble.predict(folder).probabilities, expected, atol=1e-12, rtol=0)


def test_behaviors_combine_by_the_product_of_probabilities(runs, tiny_root):
    execution = next(p for p in sorted((tiny_root / "rc_data").glob("*/trial_1/exec_1")))
    hold, tap = (Predictor.load(runs[b]).predict(execution / b) for b in ("hold", "tap"))
    both = combine([hold, tap])
    product = hold.probabilities * tap.probabilities
    np.testing.assert_allclose(both.probabilities, product / product.sum(), rtol=1e-9)
    assert both.behaviors == ("hold", "tap")


def _predict_cli(*args: str, fresh_interpreter: bool = False) -> subprocess.CompletedProcess:
    """``python predict.py *args``: forked from `tests.processes`' server, or (``fresh_interpreter``) as a
    new interpreter, which shows the command also starts from nothing."""
    env = os.environ | {"OMP_NUM_THREADS": "1"}
    if not fresh_interpreter:
        return run_script(REPO / "predict.py", *args, cwd=REPO, env=env)
    return subprocess.run(
        [sys.executable, str(REPO / "predict.py"), *args], cwd=REPO, env=env, capture_output=True, text=True
    )


def test_the_command_prints_a_table_or_json_and_combines_behaviors(runs, tiny_root):
    execution = next(p for p in sorted((tiny_root / "rc_data").glob("*/trial_1/exec_1")))
    expected = combine([Predictor.load(runs[b]).predict(execution / b) for b in ("hold", "tap")])
    done = _predict_cli(
        f"checkpoint=[{runs['hold']},{runs['tap']}]",
        f"recording={execution}",
        "top_k=2",
        "--json",
        fresh_interpreter=True,
    )
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert [t["class"] for t in out["top"]] == [c for c, _ in expected.top(2)]
    assert out["behaviors"] == ["hold", "tap"] and len(out["checkpoints"]) == 2
    one = _predict_cli(
        f"checkpoint={runs['hold']}", f"recording={execution}", "--json"
    )  # exec_<k> for one too
    assert one.returncode == 0, one.stderr
    alone = Predictor.load(runs["hold"]).predict(execution / "hold")
    assert json.loads(one.stdout)["top"] == alone.as_dict(5)["top"]
    table = _predict_cli(f"checkpoint={runs['hold']}", f"recording={execution / 'hold'}", "ensemble=true")
    assert table.returncode == 0, table.stderr
    assert (
        "ensemble of" in table.stdout and "probability" in table.stdout and "modalities used" in table.stdout
    )


def _copy_recording(root: Path, recording_id: str, to: Path) -> Path:
    for part in ["rc_data", *(p.name for p in root.glob("vision_data_part*"))]:
        source = root / part / recording_id
        if source.is_dir():
            shutil.copytree(source, to / part / recording_id)
    return to / "rc_data" / recording_id


def test_bad_input_is_a_clear_error(runs, tiny_root, tmp_path):
    checkpoint = runs["hold"] / "fold0" / "checkpoints" / "best.ckpt"
    predictor = Predictor.from_checkpoint(checkpoint)
    folder = _copy_recording(tiny_root, "ball_base/trial_1/exec_1/hold", tmp_path / "copy")
    wav = next((folder / "hearing").glob("*.wav"))
    wav.unlink()
    with pytest.raises(DatasetError, match=r"hearing/<timestamp>\.wav: missing; expected one \.wav file"):
        predictor.predict(folder)
    with pytest.raises(ValueError, match="not trained with modality dropout"):
        predictor.predict(folder, allow_missing=True)
    (folder / "proprioception" / "ttrq0.txt").write_text("not\ttorques\n")
    with pytest.raises(DatasetError, match="ttrq0.txt: invalid; expected an integer nanosecond timestamp"):
        predictor.predict(folder)
    with pytest.raises(FileNotFoundError, match="expected a CY101 execution folder"):
        predictor.predict(tmp_path)
    with pytest.raises(FileNotFoundError, match="expected a CY101 execution folder of hold"):
        predictor.predict(_folder(tiny_root, "ball_base/trial_1/exec_1/tap"))  # another behavior's
    with pytest.raises(ValueError, match=r"frames must be uint8 RGB \[N, H, W, 3\]"):
        predictor.predict(RawRecording(frames=np.zeros((3, 90, 120), np.uint8)))
    with pytest.raises(ValueError, match="audio must be mono samples"):
        predictor.predict(RawRecording(np.zeros((2, 90, 120, 3), np.uint8), np.zeros((10, 2)), 44100.0))
    with pytest.raises(FileNotFoundError, match=f"a folder; expected a checkpoint file such as {checkpoint}"):
        load_task(runs["hold"])  # what export.py, which takes one file, is given a run folder
    with pytest.raises(FileNotFoundError, match="absent.ckpt: no such checkpoint file"):
        load_task(tmp_path / "absent.ckpt")
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(checkpoint.read_bytes()[:1000])
    with pytest.raises(ValueError, match="corrupt.ckpt: not a readable checkpoint"):
        load_task(corrupt)
    other = torch.load(checkpoint, weights_only=False)
    other["hyper_parameters"]["spec"]["preprocessing"] = {}  # as a bottle-contents model's spec records
    torch.save(other, tmp_path / "contents.ckpt")
    with pytest.raises(ValueError, match="contents.ckpt: a classification model of other data"):
        load_task(tmp_path / "contents.ckpt")
    done = _predict_cli(f"checkpoint={corrupt}", f"recording={folder}")
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith(f"Error: {corrupt}: not a readable checkpoint")
