"""What the entry points (``train.py``, ``evaluate.py``, ``predict.py``, ``export.py``) share, kept light:
it imports neither torch nor Lightning, so an entry point that imports its work inside ``main`` answers a
mistyped override (which Hydra rejects before ``main`` runs) in about a second, and ``--help`` in the few
seconds Hydra takes to list the config groups."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

from omegaconf.errors import MissingMandatoryValue

from mmnet.data.problems import DatasetError
from mmnet.errors import ConfigError


@contextmanager
def reported_errors(*also: type[Exception]) -> Iterator[None]:
    """Bad input ends an entry point with its message alone (every path and what was expected, and the
    hint) and exit status 1, not a traceback; ``HYDRA_FULL_ERROR=1`` keeps the traceback. Bad input is a
    `DatasetError`, a missing file, a `ConfigError` or a mandatory config value left out (``???``);
    ``also``: more exception types that an entry point raises only for bad input (``predict.py``:
    ValueError)."""
    try:
        yield
    except (MissingMandatoryValue, DatasetError, FileNotFoundError, ConfigError, *also) as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        message = str(error)
        if isinstance(error, MissingMandatoryValue):
            message = f"{error.full_key} has no value: give it on the command line ({error.full_key}=...)"
        print(f"Error: {message}", file=sys.stderr)
        raise SystemExit(1) from None
