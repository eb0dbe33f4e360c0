"""numpy's BLAS on one thread while a prediction preprocesses, so that its threads leave torch the cores.

OpenBLAS threads spin for a while after each call before they sleep. librosa's mel filterbank runs on
them, and right after a recording's preprocessing they took the cores from torch's threads: the model
call that takes 20 ms alone took 50-120 ms after a folder's features, on this project's 2-core CPU.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from functools import cache

from threadpoolctl import ThreadpoolController


@cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()  # the libraries loaded by now (numpy's, scipy's), found once: ~20 ms


def one_blas_thread() -> AbstractContextManager:
    """A context in which numpy's and scipy's BLAS use one thread (about 10 us to enter)."""
    return _controller().limit(limits=1, user_api="blas")
