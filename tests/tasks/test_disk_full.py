"""A disk that fills mid-write: the file being written is left as it was, and the rerun completes to the
outputs of a run that never failed."""

from __future__ import annotations

import errno
import json

import pytest
import torch

from mmnet.run import train
from tests.configs import compose_train
from tests.test_train_entry import _tiny_overrides


@pytest.fixture
def overrides(tiny_root, tmp_path):
    return [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        "model=haptic",
        "behavior=hold",
        "cv.folds=[0,1]",
        "trainer.max_epochs=3",
        "parallel_folds=1",  # the folds one after another, in this process, so that the nth write is fold 1's
    ]


def _fill_the_disk_at(monkeypatch, name: str, nth: int) -> None:
    """The ``nth`` torch.save to a file called ``name`` writes half its bytes, then fails as a full disk."""
    real, calls = torch.save, []

    def save(obj, f, *args, **kwargs):
        if f".{name}.tmp-" in str(f):  # mmnet.files' temporary name for ``name``
            calls.append(f)
            if len(calls) == nth:
                real(obj, f, *args, **kwargs)
                with open(f, "r+b") as out:
                    out.truncate(out.seek(0, 2) // 2)
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", save)


def _outputs(run):
    out = {"results.json": json.loads((run / "results.json").read_text())}
    for k in (0, 1):
        out[f"fold{k}/metrics.json"] = json.loads((run / f"fold{k}" / "metrics.json").read_text())
        out[f"fold{k}/probs"] = torch.load(run / f"fold{k}" / "predictions.pt", weights_only=True)["probs"]
    return out


@pytest.mark.parametrize(("name", "nth"), [("last.ckpt", 2), ("predictions.pt", 2)])
def test_a_full_disk_leaves_the_previous_file_whole_and_the_rerun_completes(
    overrides, tmp_path, monkeypatch, name, nth
):
    reference = tmp_path / "reference"
    train(compose_train(overrides), reference)
    run = tmp_path / "run"
    with monkeypatch.context() as patch:
        _fill_the_disk_at(patch, name, nth)
        with pytest.raises(OSError, match="No space left"):
            train(compose_train(overrides), run)
    assert not list(run.rglob("*.tmp-*")), "no temporary file outlives a failed write"
    if name == "last.ckpt":  # the second epoch's failed: the first epoch's checkpoint is whole
        assert torch.load(run / "fold0" / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 2
    else:  # fold 1's predictions failed: fold 0 is finished, fold 1 has no partial outputs
        assert (run / "fold0" / "metrics.json").is_file()
        assert (
            not (run / "fold1" / "predictions.pt").exists() and not (run / "fold1" / "metrics.json").exists()
        )
    train(compose_train(overrides), run)
    resumed, expected = _outputs(run), _outputs(reference)
    assert resumed.keys() == expected.keys()
    for key in expected:
        if key.endswith("probs"):
            assert torch.equal(resumed[key], expected[key]), key
        else:
            assert resumed[key] == expected[key], key
