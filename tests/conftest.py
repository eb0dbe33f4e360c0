"""Each dataset's tiny generated data lives beside its tests (``tests/data/<dataset>/fixtures.py``); the
fixtures are registered here so that the task and report tests can use them too."""

pytest_plugins = [
    "tests.data.cy101.fixtures",
    "tests.data.cereal.fixtures",
    "tests.data.bottles.fixtures",
    "tests.data.scenes.fixtures",
]


def pytest_configure(config):
    """Freed memory is kept for reuse, as in a training run (`mmnet.tasks.allocator`). Under pytest-xdist
    (``make test``), each worker gets an equal share of the cores as torch threads, and so do the
    processes its tests start (through ``OMP_NUM_THREADS``): workers whose threads outnumber the cores
    would stall each other."""
    import os

    from mmnet.tasks.allocator import reuse_freed_memory

    reuse_freed_memory()

    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0"))
    if workers > 1:
        import torch

        threads = max(1, len(os.sched_getaffinity(0)) // workers)
        os.environ["OMP_NUM_THREADS"] = str(threads)
        torch.set_num_threads(threads)
