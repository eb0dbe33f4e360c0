"""numpy's and scipy's BLAS on one thread wherever features are computed, and while a prediction runs.

Two reasons, both measured on this project's 2-core CPU:

- Determinism. OpenBLAS splits a product's sums among its threads, so their rounding depends on how many
  there are: the same recording's log-mel features differed in 8% of their values (by up to 2e-6 dB)
  between one and two threads. A feature cache built inside a parallel sweep's worker (joblib limits its
  BLAS to one thread) and one built by ``make train`` (two) differed so, and the folds trained on them
  differed by up to 10 points of accuracy. Features computed on one thread are the same whoever calls.
  Feature functions whose products round the same on any thread count (the VGGish patches and the HTK
  MFCCs, float64 throughout: checked bit for bit) need no limit.
- Speed. OpenBLAS threads spin for a while after each call before they sleep; right after a recording's
  preprocessing they took the cores from torch's threads, and a model call that takes 20 ms alone took
  50-120 ms.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from contextlib import AbstractContextManager
from functools import cache
from typing import ParamSpec, TypeVar

from threadpoolctl import ThreadpoolController

P = ParamSpec("P")
R = TypeVar("R")


@cache
def _controller() -> ThreadpoolController:
    return ThreadpoolController()  # the libraries loaded by now (numpy's, scipy's), found once: ~20 ms


def one_blas_thread() -> AbstractContextManager:
    """A context in which numpy's and scipy's BLAS use one thread (about 10 us to enter)."""
    return _controller().limit(limits=1, user_api="blas")


def on_one_blas_thread(fn: Callable[P, R]) -> Callable[P, R]:
    """``fn`` run inside `one_blas_thread` (for feature functions, whose values must not depend on the
    caller's threads)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        with one_blas_thread():
            return fn(*args, **kwargs)

    return wrapper
