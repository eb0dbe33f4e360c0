"""Rows read from a memory-mapped array leave no pages resident in the process, and are exact copies."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mmnet.data.memmaps import copy_rows, write_row


def _resident_kib(path: Path) -> int:
    """This process's resident KiB of the mappings of ``path`` (``/proc/self/smaps``)."""
    total, inside = 0, False
    for line in Path("/proc/self/smaps").read_text().splitlines():
        fields = line.split()
        if fields and "-" in fields[0] and len(fields) >= 5:  # a mapping's header line
            inside = fields[-1] == str(path)
        elif inside and fields[0] == "Rss:":
            total += int(fields[1])
    return total


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux's /proc/self/smaps")
def test_rows_are_copied_and_their_pages_released(tmp_path):
    path = tmp_path / "rows.npy"
    data = np.random.default_rng(0).integers(0, 255, size=(64, 256, 1024), dtype=np.uint8)  # 16 MiB
    np.save(path, data)
    plain = np.load(path, mmap_mode="r")
    kept = [np.array(plain[i]) for i in range(len(plain))]
    assert _resident_kib(path) > 12 * 1024  # plain reading leaves the file's pages mapped in
    del plain, kept
    released = np.load(path, mmap_mode="r")
    rows = [copy_rows(released, i) for i in range(len(released))]
    chunk = copy_rows(released, np.array([3, 9, 40]))
    assert _resident_kib(path) < 1024
    assert all(np.array_equal(r, data[i]) for i, r in enumerate(rows))
    assert np.array_equal(chunk, data[[3, 9, 40]])
    assert np.array_equal(copy_rows(data, 5), data[5])  # arrays in memory are copied as they are


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux's /proc/self/smaps")
def test_written_rows_reach_the_file_and_leave_no_pages_resident(tmp_path):
    path = tmp_path / "written.npy"
    data = np.random.default_rng(1).integers(0, 255, size=(64, 256, 1024), dtype=np.uint8)  # 16 MiB
    out = np.lib.format.open_memmap(path, mode="w+", shape=data.shape, dtype=data.dtype)
    for i, row in enumerate(data):
        write_row(out, i, row)
    assert _resident_kib(path) < 1024  # assigning rows alone would leave all 16 MiB resident
    out.flush()
    del out
    assert np.array_equal(np.load(path), data)
