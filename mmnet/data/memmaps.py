"""Reading rows of a memory-mapped array without keeping them resident.

A memory-mapped feature cache is read one recording at a time, but every page a process has read stays
mapped into it, so its resident memory grows with the dataset even though it holds one batch: 3.1 GiB
for the default shake set and 4.2 GiB for twice the objects, in one fold of the main job. `copy_rows`
copies the rows it is asked for and then tells the kernel the process no longer needs those pages
(``madvise(MADV_DONTNEED)``): they stay in the page cache, so reading them again costs no disk access,
but they no longer count against the process. `write_row` does the same for the rows a cache build
writes: their pages of a shared file mapping stay in the page cache, which writes them to the file, so
nothing written is lost.
"""

from __future__ import annotations

import mmap

import numpy as np

__all__ = ["copy_rows", "write_row"]


def _mapping(array: np.ndarray) -> tuple[mmap.mmap, int] | None:
    """The mmap under a whole-file ``np.memmap`` and where the array's data starts in it."""
    if not isinstance(array, np.memmap) or not isinstance(getattr(array, "_mmap", None), mmap.mmap):
        return None
    start = array.offset % mmap.ALLOCATIONGRANULARITY  # numpy maps from the granularity below offset
    return array._mmap, start


def copy_rows(array: np.ndarray, rows) -> np.ndarray:
    """``np.array(array[rows])``, then, for a C-contiguous ``np.memmap``, the pages of the rows' span
    released from this process (rows between the first and last included; a page shared with a
    neighbouring row is released too and read back from the page cache when needed).

    Args:
        array: ``[N, ...]``, in memory or memory-mapped.
        rows: one row index or an index array.

    Returns:
        A copy in memory, ``[...]`` or ``[len(rows), ...]``.
    """
    out = np.array(array[rows])
    _release(array, rows)
    return out


def write_row(array: np.ndarray, row: int, value) -> None:
    """``array[row] = value``, then, for a C-contiguous ``np.memmap``, the row's pages released from this
    process (as `copy_rows` releases what it reads)."""
    array[row] = value
    _release(array, row)


def _release(array: np.ndarray, rows) -> None:
    """Release the pages spanning ``rows`` of a C-contiguous whole-file ``np.memmap`` from this process;
    anything else is left as it is."""
    mapping = _mapping(array)
    if mapping is None or not array.flags.c_contiguous or not hasattr(mmap, "MADV_DONTNEED"):
        return
    mm, start = mapping
    indices = np.atleast_1d(np.asarray(rows))
    if indices.size == 0:
        return
    row_bytes = array.strides[0]
    first = start + int(indices.min()) * row_bytes
    last = start + (int(indices.max()) + 1) * row_bytes
    page = mmap.PAGESIZE
    begin = first - first % page
    end = min(len(mm), last + (-last) % page)
    if end > begin:
        mm.madvise(mmap.MADV_DONTNEED, begin, end - begin)
