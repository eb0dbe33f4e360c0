"""Exported models give the checkpoint's probabilities (onnxruntime and TorchScript, any batch size) and load
in a process that has no mmnet."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch

from mmnet.export import export
from mmnet.predict import Predictor
from mmnet.run import train
from tests.configs import compose_train
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

REPO = Path(__file__).resolve().parents[1]

NO_MMNET = """
import json, sys
sys.modules["mmnet"] = None  # importing mmnet now fails: the file must load without it
import numpy as np
path, fmt, pairs = sys.argv[1], sys.argv[2], sys.argv[3:]  # inputs.npz, probabilities.npy, ...
if fmt == "onnx":
    import onnxruntime
    session = onnxruntime.InferenceSession(path)
    names = [i.name for i in session.get_inputs()]
    meta = json.loads(session.get_modelmeta().custom_metadata_map["mmnet"])
    def run(arrays):
        return session.run(None, dict(zip(names, arrays)))[0]
else:
    import torch
    extra = {"mmnet.json": ""}
    model = torch.jit.load(path, _extra_files=extra)
    meta = json.loads(extra["mmnet.json"])
    def run(arrays):
        with torch.no_grad():
            return model(*[torch.from_numpy(a) for a in arrays]).numpy()
for inputs, out in zip(pairs[::2], pairs[1::2]):
    loaded = np.load(inputs)
    np.save(out, run([loaded[k] for k in loaded.files]))
print(json.dumps(meta["classes"]))
"""


@pytest.fixture(scope="module")
def checkpoint(tiny_root, tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("export")
    overrides = [*_tiny_overrides(tiny_root, tmp / "cache"), *SMALL_MODEL, "behavior=hold", "cv.folds=[0]"]
    train(compose_train(overrides), tmp / "run")
    return tmp / "run" / "fold0" / "checkpoints" / "best.ckpt"


def _raw_batch(predictor: Predictor, root: Path, n: int) -> dict[str, np.ndarray]:
    folders = sorted((root / "rc_data").glob("*/trial_1/exec_1/hold"))[:n]
    raws = [predictor.raw_inputs(f) for f in folders]
    return {m: np.stack([r[m] for r in raws]) for m in predictor.modalities}


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_the_exported_model_gives_the_checkpoints_probabilities_without_mmnet(
    checkpoint, tiny_root, tmp_path, fmt
):
    path = export(checkpoint, fmt, tmp_path / f"model.{fmt}")
    predictor = Predictor.from_checkpoint(checkpoint)
    sizes, expected, files = (1, 3), {}, []  # the batch size is free
    for n in sizes:
        raw = _raw_batch(predictor, tiny_root, n)
        expected[n] = predictor.probabilities(raw, predictor.modalities)
        np.savez(tmp_path / f"inputs{n}.npz", **raw)
        files += [str(tmp_path / f"inputs{n}.npz"), str(tmp_path / f"p{n}.npy")]
    done = subprocess.run(  # a new interpreter, which has never imported mmnet
        [sys.executable, "-c", NO_MMNET, str(path), fmt, *files],
        capture_output=True,
        text=True,
        env=os.environ | {"OMP_NUM_THREADS": "1"},
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    for n in sizes:
        probabilities = np.load(tmp_path / f"p{n}.npy")
        assert probabilities.shape == expected[n].shape == (n, len(predictor.classes))
        np.testing.assert_allclose(probabilities, expected[n], atol=1e-4, rtol=0)
    assert json.loads(done.stdout) == list(predictor.classes)


def test_onnx_in_process_and_a_bad_format(checkpoint, tiny_root, tmp_path):
    path = export(checkpoint, "onnx")
    assert path == checkpoint.with_suffix(".onnx") and path.is_file()
    session = onnxruntime.InferenceSession(str(path))
    assert [i.name for i in session.get_inputs()] == ["vision", "audio", "haptic"]
    with pytest.raises(ValueError, match="format='tflite': expected one of"):
        export(checkpoint, "tflite")
    assert not list(checkpoint.parent.glob(".*.export"))
    done = subprocess.run(
        [sys.executable, str(REPO / "export.py"), f"checkpoint={checkpoint}", "format=torchscript"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert torch.jit.load(str(checkpoint.with_suffix(".pt"))) is not None
