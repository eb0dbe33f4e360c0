"""RIFF/WAVE header checks that libsndfile does not make: it silently shortens a truncated file."""

from __future__ import annotations

import struct
from pathlib import Path


def wav_truncation(path: Path) -> str | None:
    """Compare a WAVE file's declared data size with the bytes actually present.

    Returns:
        None for a whole file, else a sentence saying what is wrong.
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return "a RIFF/WAVE header"
        offset = 12
        while True:
            chunk = f.read(8)
            if len(chunk) < 8:
                return "a 'data' chunk"
            chunk_id, chunk_size = chunk[:4], struct.unpack("<I", chunk[4:])[0]
            offset += 8
            if chunk_id == b"data":
                present = size - offset
                if present < chunk_size:
                    return (
                        f"{chunk_size} bytes of samples as its header declares (found {present}: truncated)"
                    )
                return None
            offset += chunk_size + (chunk_size & 1)
            f.seek(offset)
