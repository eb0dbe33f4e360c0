"""Torch's thread count follows ``threads``, or an equal share of the cores among parallel sweep jobs; the
folds trained at once follow ``parallel_folds``, or the cores on a CPU."""

from __future__ import annotations

import pytest
import torch

import mmnet.run
from mmnet.run import MAX_FOLD_WORKERS, configure_threads, fold_workers, parallel_jobs, train
from tests.configs import compose_train


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_threads_are_set_explicitly_or_shared_among_parallel_jobs(restore_threads):
    assert configure_threads(1) == torch.get_num_threads() == 1
    assert configure_threads(None, jobs=2, cores=4) == 2
    assert configure_threads(None, jobs=4, cores=2) == 1  # never below one
    assert configure_threads(3, jobs=2, cores=2) == 3  # an explicit setting wins
    before = torch.get_num_threads()
    assert configure_threads(None, jobs=None) == before  # outside a parallel sweep: left as it is
    assert configure_threads(None, jobs=1, cores=8) == before
    with pytest.raises(ValueError, match="threads=0"):
        configure_threads(0)
    assert parallel_jobs() is None  # not inside a Hydra multirun


def test_train_honours_the_thread_setting_before_any_fold(restore_threads, monkeypatch):
    seen = []

    def record(job, run_dir, workers, adapt_to_load):
        seen.append((torch.get_num_threads(), adapt_to_load))

    monkeypatch.setattr(mmnet.run, "cross_validate", record)
    torch.set_num_threads(2)
    train(compose_train(["threads=1"]), "unused")
    train(compose_train(["threads=1", "parallel_folds=2"]), "unused")
    # the default adapts the folds at once to the machine's load; a setting is kept as given
    assert seen == [(1, True), (1, False)]


def test_folds_train_at_once_on_a_cpu_one_per_core_and_one_at_a_time_elsewhere():
    cpu = compose_train(["trainer.accelerator=cpu"])
    assert fold_workers(cpu, cores=2) == 2
    assert fold_workers(cpu, cores=16) == MAX_FOLD_WORKERS
    assert fold_workers(cpu, sweep_jobs=2, cores=2) == 1  # a parallel sweep's jobs already fill the cores
    assert fold_workers(cpu, cores=1) == 1
    assert fold_workers(compose_train(["trainer.accelerator=cpu", "threads=2"]), cores=8) == 1
    assert fold_workers(compose_train(["trainer.accelerator=cpu", "threads=1"]), cores=8) == 5
    assert fold_workers(compose_train(["trainer=gpu"]), cores=8) == 1
    assert fold_workers(compose_train(["trainer=ddp", "trainer.accelerator=cpu"]), cores=8) == 1
    assert fold_workers(compose_train(["parallel_folds=3"]), cores=2) == 3  # an explicit setting wins
    with pytest.raises(ValueError, match="parallel_folds=0"):
        fold_workers(compose_train(["parallel_folds=0"]))
    with pytest.raises(ValueError, match="parallel_folds=2 with threads=2"):
        fold_workers(compose_train(["parallel_folds=2", "threads=2"]))


def test_prediction_runs_numpy_blas_on_one_thread_and_gives_it_back():
    from threadpoolctl import threadpool_info, threadpool_limits

    from mmnet.data.blas import one_blas_thread

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    with threadpool_limits(2, user_api="blas"):  # as numpy starts on this 2-core machine
        before = blas_threads()
        if not before or any(n < 2 for n in before):
            pytest.skip("numpy's BLAS runs one thread at most here: nothing to limit")
        with one_blas_thread():
            assert blas_threads() == [1] * len(before)
        assert blas_threads() == before


def test_features_are_the_same_whatever_the_callers_blas_threads():
    """OpenBLAS's sums round by its thread count: the audio features are computed on one thread, so a
    cache built in a sweep's worker (one BLAS thread) equals one built by ``make train`` (two)."""
    import numpy as np
    from threadpoolctl import threadpool_info, threadpool_limits

    from mmnet.config import ExplorationFeatures
    from mmnet.data.bottles.features import bottle_mfcc
    from mmnet.data.bottles.probe import clip_features
    from mmnet.data.cy101.features import log_mel_delta

    samples = np.random.default_rng(0).normal(scale=0.1, size=6 * 44100).astype(np.float32)
    features = {
        "log-mel and delta": lambda: log_mel_delta(samples, 44100, 305, ExplorationFeatures()),
        "bottle MFCC": lambda: bottle_mfcc(samples, 44100),
        "probe MFCC statistics": lambda: clip_features(samples, 44100),
    }
    with threadpool_limits(2, user_api="blas"):
        if any(i["num_threads"] < 2 for i in threadpool_info() if i["user_api"] == "blas"):
            pytest.skip("numpy's BLAS runs one thread at most here: nothing differs")
        on_two = {name: f() for name, f in features.items()}
    with threadpool_limits(1, user_api="blas"):
        on_one = {name: f() for name, f in features.items()}
    for name in features:
        np.testing.assert_array_equal(on_two[name], on_one[name], err_msg=name)
