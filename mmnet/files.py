"""File helpers every layer shares: atomic writes and input fingerprints.

An atomic write goes to a temporary file beside its target and is renamed over it, so a killed run
leaves either the old file or the new one, never half of one; the temporary file never outlives the call.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _write_atomically(path: Path | str, write: Callable[[Path], None], suffix: str = "") -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path`` (ending in ``suffix``), then rename it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}{suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text(path: Path | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return _write_atomically(path, lambda tmp: tmp.write_text(text))


def write_bytes(path: Path | str, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return _write_atomically(path, lambda tmp: tmp.write_bytes(data))


def write_json(path: Path | str, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text(path, json.dumps(obj, indent=2))


def save_torch(path: Path | str, obj: Any) -> Path:
    """``torch.save`` ``obj`` to ``path`` atomically."""
    import torch  # the data layer writes no tensors: torch is imported by those who do

    return _write_atomically(path, lambda tmp: torch.save(obj, tmp))


def save_npz(path: Path | str, **arrays: np.ndarray) -> Path:
    """``numpy.savez`` ``arrays`` to ``path`` atomically (``path`` should end in ``.npz``)."""
    return _write_atomically(path, lambda tmp: np.savez(tmp, **arrays), suffix=".npz")


def save_figure(fig: Figure, path: Path | str, dpi: int = 120) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically."""
    return _write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight"))


def digest(obj: Any) -> str:
    """SHA-256 (hex) of ``obj`` as sorted-key JSON (other types by ``str``): a cache key of settings."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def fingerprint(root: Path | str, paths: Iterable[Path]) -> str:
    """SHA-256 of every input file's path relative to ``root``, size and modification time (ns).

    A cache stores it beside what it computed from ``paths``; a different value on the next read means
    an input changed (or moved), and the entry is stale.
    """
    entries = []
    for p in paths:
        st = Path(p).stat()
        entries.append((os.path.relpath(p, root), st.st_size, st.st_mtime_ns))
    return hashlib.sha256(json.dumps(entries).encode()).hexdigest()
