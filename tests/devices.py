"""The devices a device-parametrized test runs on: the CPU always, CUDA where a CUDA device exists (on
this project's CPU machines the CUDA cases skip; `bench/gpu.sh` runs them on a GPU)."""

from __future__ import annotations

import pytest
import torch

DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")),
]
