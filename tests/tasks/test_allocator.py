"""Freed memory kept for reuse (`mmnet.tasks.allocator`): the promise is no new page faults for a
tensor allocated again after it was freed, which is what the kernel's zeroed pages cost each step."""

import resource
import sys

import pytest

from mmnet.tasks.allocator import reuse_freed_memory
from tests.processes import call_in_fresh_process

TENSOR_MB = 40  # a batch of five 61-frame videos as floats is 39.5 MB
REPEATS = 10


def _page_faults(mb: int, repeats: int) -> int:
    import torch

    start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        tensor = torch.ones(mb << 18)  # float32: mb MiB, every page written
        del tensor
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start


def _faults_before_and_after() -> None:
    before = _page_faults(TENSOR_MB, REPEATS)
    assert reuse_freed_memory()
    _page_faults(TENSOR_MB, 4)  # the heap grows to hold it (once or twice, as small blocks interleave)
    after = _page_faults(TENSOR_MB, REPEATS)
    print(before, after)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_freed_tensor_is_allocated_again_from_pages_kept_for_it():
    done = call_in_fresh_process(_faults_before_and_after, timeout=120)
    assert done.returncode == 0, done.stderr
    before, after = map(int, done.stdout.split())
    pages = REPEATS * (TENSOR_MB << 20) // resource.getpagesize()
    assert before >= 0.9 * pages  # glibc's defaults: fresh pages for every 40 MB tensor
    # reused: at most two of the ten (small blocks allocated between them can still make the heap grow
    # once more in a busy process), against every one before
    assert after <= 0.2 * pages
