"""Atomic writes leave the old file or the new one and no temporary file; fingerprints and digests."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from mmnet import files
from mmnet.files import digest, fingerprint, save_figure, save_npz, save_torch, write_json, write_text


def _siblings(path: Path) -> list[str]:
    """Every entry of ``path``'s folder but ``path`` itself (temporary files start with a dot)."""
    return sorted(p.name for p in path.parent.iterdir() if p != path)


def test_write_json_writes_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "out.json"
    obj = {"a": [1, 2.5, "x"], "b": {"c": None}}
    assert write_json(target, obj) == target
    assert json.loads(target.read_text()) == obj
    assert _siblings(target) == []


def test_write_json_replaces_an_existing_file(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"old": 1})
    write_json(target, {"new": 2})
    assert json.loads(target.read_text()) == {"new": 2}
    assert _siblings(target) == []


def test_write_text_writes_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "notes.txt"
    assert write_text(str(target), "hello\nworld\n") == target
    assert target.read_text() == "hello\nworld\n"
    assert _siblings(target) == []


def test_save_torch_writes_and_leaves_no_temporary(tmp_path):
    torch = pytest.importorskip("torch")
    target = tmp_path / "state.pt"
    obj = {"w": torch.arange(6.0).reshape(2, 3), "step": 3}
    assert save_torch(target, obj) == target
    loaded = torch.load(target, weights_only=True)
    assert loaded["step"] == 3
    assert torch.equal(loaded["w"], obj["w"])
    assert _siblings(target) == []


def test_save_npz_writes_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "arrays.npz"
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    b = np.array([1, 2, 3], dtype=np.int64)
    assert save_npz(target, a=a, b=b) == target
    with np.load(target) as z:
        assert sorted(z.files) == ["a", "b"]
        np.testing.assert_array_equal(z["a"], a)
        np.testing.assert_array_equal(z["b"], b)
    # numpy.savez appends .npz to a name without it: the temporary must end in .npz so nothing strays
    assert _siblings(target) == []


def test_save_figure_writes_png_and_leaves_no_temporary(tmp_path):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [0, 1])
    target = tmp_path / "plot.png"
    try:
        assert save_figure(fig, target, dpi=20) == target
    finally:
        plt.close(fig)
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _siblings(target) == []


def test_failed_json_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"old": 1})
    before = target.read_bytes()
    with pytest.raises(TypeError):
        write_json(target, {"bad": object()})  # json cannot serialise it
    assert target.read_bytes() == before
    assert _siblings(target) == []


def test_failed_json_write_creates_nothing(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(TypeError):
        write_json(target, {1, 2})
    assert list(tmp_path.iterdir()) == []


def test_write_failing_midway_keeps_the_old_file_and_removes_the_temporary(tmp_path, monkeypatch):
    """The write callable has already written part of the temporary file when it raises."""
    target = tmp_path / "out.txt"
    write_text(target, "old content")
    seen = []

    def half_write(tmp: Path) -> None:
        tmp.write_text("half of the new")
        seen.append(tmp)
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        files._write_atomically(target, half_write)
    assert seen and seen[0].parent == target.parent and seen[0] != target
    assert target.read_text() == "old content"
    assert _siblings(target) == []


def test_failed_rename_removes_the_temporary(tmp_path, monkeypatch):
    target = tmp_path / "out.json"
    write_json(target, {"old": 1})

    def fail_replace(self, other):
        raise OSError("rename failed")

    monkeypatch.setattr(Path, "replace", fail_replace)
    with pytest.raises(OSError, match="rename failed"):
        write_json(target, {"new": 2})
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"old": 1}
    assert _siblings(target) == []


def test_failed_torch_and_npz_writes_keep_the_old_file(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    pt, npz = tmp_path / "state.pt", tmp_path / "arrays.npz"
    save_torch(pt, {"x": 1})
    save_npz(npz, a=np.zeros(2))
    pt_before, npz_before = pt.read_bytes(), npz.read_bytes()

    def torch_boom(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"partial")
        raise RuntimeError("torch.save failed")

    def npz_boom(file, *args, **kwargs):
        Path(file).write_bytes(b"partial")
        raise RuntimeError("savez failed")

    monkeypatch.setattr(torch, "save", torch_boom)
    monkeypatch.setattr(np, "savez", npz_boom)
    with pytest.raises(RuntimeError, match="torch.save failed"):
        save_torch(pt, {"x": 2})
    with pytest.raises(RuntimeError, match="savez failed"):
        save_npz(npz, a=np.ones(2))
    assert pt.read_bytes() == pt_before
    assert npz.read_bytes() == npz_before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arrays.npz", "state.pt"]


def test_failed_json_dumps_via_monkeypatch_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "out.json"
    write_json(target, {"old": 1})

    def boom(*args, **kwargs):
        raise ValueError("cannot serialise")

    monkeypatch.setattr(files.json, "dumps", boom)
    with pytest.raises(ValueError, match="cannot serialise"):
        write_json(target, {"new": 2})
    monkeypatch.undo()
    assert json.loads(target.read_text()) == {"old": 1}
    assert _siblings(target) == []


@pytest.fixture
def inputs(tmp_path):
    root = tmp_path / "root"
    (root / "sub").mkdir(parents=True)
    paths = [root / "a.bin", root / "sub" / "b.bin"]
    paths[0].write_bytes(b"aaaa")
    paths[1].write_bytes(b"bbbbbb")
    for i, p in enumerate(paths):  # fixed, distinct times: the test does not depend on the clock
        os.utime(p, ns=(1_600_000_000_000_000_000 + i, 1_600_000_000_000_000_000 + i))
    return root, paths


def test_fingerprint_is_stable_for_the_same_files(inputs):
    root, paths = inputs
    first = fingerprint(root, paths)
    assert fingerprint(root, list(paths)) == first
    assert fingerprint(str(root), (p for p in paths)) == first
    assert len(first) == 64 and int(first, 16) >= 0


def test_fingerprint_changes_with_size(inputs):
    root, paths = inputs
    before = fingerprint(root, paths)
    st = paths[0].stat()
    paths[0].write_bytes(b"aaaaa")
    os.utime(paths[0], ns=(st.st_atime_ns, st.st_mtime_ns))  # same mtime: only the size differs
    assert paths[0].stat().st_mtime_ns == st.st_mtime_ns
    assert fingerprint(root, paths) != before


def test_fingerprint_changes_with_mtime(inputs):
    root, paths = inputs
    before = fingerprint(root, paths)
    st = paths[1].stat()
    os.utime(paths[1], ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
    assert fingerprint(root, paths) != before
    os.utime(paths[1], ns=(st.st_atime_ns, st.st_mtime_ns))
    assert fingerprint(root, paths) == before


def test_fingerprint_changes_when_a_file_is_renamed(inputs):
    root, paths = inputs
    before = fingerprint(root, paths)
    moved = paths[0].with_name("renamed.bin")
    paths[0].rename(moved)  # rename keeps size and mtime: only the relative path differs
    assert fingerprint(root, [moved, paths[1]]) != before


def test_fingerprint_depends_on_the_set_of_files(inputs):
    root, paths = inputs
    assert fingerprint(root, paths[:1]) != fingerprint(root, paths)


def test_digest_is_key_order_independent():
    a = {"b": 1, "a": {"y": [1, 2], "x": "s"}}
    b = {"a": {"x": "s", "y": [1, 2]}, "b": 1}
    assert digest(a) == digest(b)
    assert len(digest(a)) == 64


def test_digest_differs_for_different_values():
    assert digest({"a": 1}) != digest({"a": 2})
    assert digest({"a": [1, 2]}) != digest({"a": [2, 1]})


def test_digest_reads_other_types_by_str():
    assert digest({"p": Path("x/y")}) == digest({"p": "x/y"})
