"""Keep the memory a training step frees in the process, for the next step to reuse.

glibc's ``malloc`` serves a request above its mmap threshold (which adapts, up to 32 MiB) with freshly
mapped pages and unmaps them at ``free``, and gives the free top of its heap back to the kernel once it
exceeds 128 KiB. A training step allocates and frees tens of tensors of 1 to 40 MiB (a batch of five
61-frame videos as floats is 39.5 MB, the haptic network's first weight gradient 36.7 MB): so every
step, the kernel maps and zeroes those pages again, one page fault per 4 KiB page. On the project's
2-core CPU that was 30% of the main job's training step (355 against 248 ms on one thread, 2026-12-23):
the "78 million minor page faults" of issue 14.

:func:`reuse_freed_memory` raises both limits, so such tensors come from the heap and their pages stay
mapped once touched. Nothing computed changes; the process keeps up to ``trim_threshold_mb`` of freed
memory at the top of its heap instead of returning it, and allocations above ``mmap_threshold_mb``
still get pages of their own, returned when freed. A forked process (a fold of
`mmnet.tasks.parallel.run_forked`) inherits the setting.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD_MB = 128
"""Requests from this size up keep getting pages of their own, returned to the kernel when freed."""
TRIM_THRESHOLD_MB = 512
"""Free memory at the top of the heap kept for reuse before glibc returns it to the kernel."""


def reuse_freed_memory(
    mmap_threshold_mb: int = MMAP_THRESHOLD_MB, trim_threshold_mb: int = TRIM_THRESHOLD_MB
) -> bool:
    """Raise glibc malloc's mmap and trim thresholds (``mallopt``) for this process and its forks.

    Returns:
        True when both were set; False on a platform without glibc (nothing changes there, and the
        process keeps its allocator's defaults).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    done = mallopt(_M_MMAP_THRESHOLD, mmap_threshold_mb << 20) == 1
    done = mallopt(_M_TRIM_THRESHOLD, trim_threshold_mb << 20) == 1 and done
    if not done:
        log.debug(
            "mallopt refused an mmap threshold of %d MiB or a trim threshold of %d MiB",
            mmap_threshold_mb,
            trim_threshold_mb,
        )
    return done
