"""Hydra's Optuna sweeper, made to resume a killed search (``hydra/sweeper=mmnet_optuna``).

hydra-optuna-sweeper stores its study (``hydra.sweeper.storage``) but, run again, it asks for
``n_trials`` new trials and numbers their jobs from 0 again. This sweeper first reads the stored study:
a trial left running by a killed search is marked failed and its parameters are asked again, first;
only the trials still missing from ``n_trials`` completed ones are run; and jobs are numbered after the
recorded trials. With each trial's folder named by its parameters (``hydra.sweep.subdir:
trial_${digest:${hydra.job.override_dirname}}``), the retried trial reruns in its old folder, where the
fold loop reuses its finished folds (`mmnet.tasks.folds`).

No ``from __future__ import annotations`` here: Hydra imports plugin modules without registering them in
``sys.modules``, where dataclasses look string annotations up.
"""

import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra_plugins.hydra_optuna_sweeper.config import OptunaSweeperConf
from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper

log = logging.getLogger(__name__)


def resume_study(storage: str | None, study_name: str | None, n_trials: int) -> tuple[int, int]:
    """Prepare a stored study to go on: stale running trials failed and their parameters enqueued.

    Returns:
        ``(trials to run, trials recorded)``: ``n_trials`` less the completed ones (at least 0), and how
        many trials the study held (the next trial's number, which numbers its job); ``(n_trials, 0)``
        without a stored study.
    """
    if storage is None or study_name is None:
        return n_trials, 0
    import optuna  # here, not above: Hydra imports every plugin module on every start, --help included
    from optuna.trial import TrialState

    try:
        study = optuna.load_study(study_name=study_name, storage=storage)
    except KeyError:  # no such study yet
        return n_trials, 0
    recorded = len(study.trials)
    stale = [t for t in study.trials if t.state == TrialState.RUNNING]
    for trial in stale:
        study._storage.set_trial_state(trial._trial_id, TrialState.FAIL)
        with warnings.catch_warnings():  # enqueue_trial is "experimental" in optuna 2.x
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.enqueue_trial(trial.params)
    completed = sum(t.state == TrialState.COMPLETE for t in study.trials)
    if stale or completed:
        log.info(
            "resuming study %s: %d trial(s) completed, %d interrupted one(s) asked again",
            study_name,
            completed,
            len(stale),
        )
    return max(0, n_trials - completed), recorded


class ResumingOptunaSweeper(OptunaSweeper):
    """`OptunaSweeper` that resumes its stored study (:func:`resume_study`)."""

    def sweep(self, arguments: list[str]) -> None:
        impl = self.sweeper
        storage = str(impl.storage) if impl.storage is not None else None
        if storage is not None and storage.startswith("sqlite:///"):
            Path(storage.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
        impl.n_trials, impl.job_idx = resume_study(storage, impl.study_name, impl.n_trials)
        return super().sweep(arguments)


@dataclass
class ResumingOptunaSweeperConf(OptunaSweeperConf):
    _target_: str = "hydra_plugins.mmnet_sweepers.resuming_optuna.ResumingOptunaSweeper"


ConfigStore.instance().store(
    group="hydra/sweeper", name="mmnet_optuna", node=ResumingOptunaSweeperConf, provider="mmnet"
)
