"""
Grids on Optuna's storages, the engine the tuning already uses: each cell of a grid (``game/method/seed``) is one
trial of one study, enqueued once; workers, on one machine or many, pull waiting trials and run them
(``sample_efficiency.run``, which writes the per-run result files and checkpoints as before).

Why Optuna and not Ray: it is already a dependency and the tuning's engine; its RDB storage (SQLite on one machine,
PostgreSQL or MySQL across machines) pops a waiting trial for one worker only (an atomic state change), keeps a
heartbeat per running trial, and fails a trial whose heartbeat went stale, after which ``RetryHeartbeatStaleTrialCallback``
puts it back in the queue. A retried cell goes on from its last checkpoint (``sample_efficiency.run`` resumes from
the result file's checkpoint). Ray would add a cluster runtime to install and keep alive for what a queue does.

No run is done twice: a cell is enqueued once, a waiting trial goes to one worker, and a worker that finds a trial
it did not enqueue (a race with the last waiting one) prunes it without running. No run is lost: a dead worker's
trial is retried (``RETRIES`` times). Every run executes a pinned commit: the study records the commit it was
enqueued at (``machine.commit``), and a worker on another commit, or on uncommitted changes of another commit,
refuses to start; each machine runs its own clone at that commit, never a checkout that someone edits.
"""

import time
import warnings
from collections.abc import Callable

import optuna
from optuna.trial import TrialState

CELL = "cell"  # the one parameter of a grid trial: "game/method/seed"
RETRIES = 3  # a cell whose worker died is retried this many times
HEARTBEAT_S, GRACE_S = 60, 300  # a running trial beats every minute; after five silent minutes it has failed


def open_study(storage_url: str, name: str, heartbeat_s: int = HEARTBEAT_S, grace_s: int = GRACE_S) -> optuna.Study:
    """The grid's study on ``storage_url`` (created if new), with heartbeats and the retry of failed trials."""
    # SQLite serialises the workers' writes: wait for the lock rather than fail (another RDB has its own locking)
    engine_kwargs = {"connect_args": {"timeout": 60}} if storage_url.startswith("sqlite") else None
    with warnings.catch_warnings():  # heartbeats are "experimental" in Optuna's eyes since 2.8
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = optuna.storages.RDBStorage(
            storage_url,
            engine_kwargs=engine_kwargs,
            heartbeat_interval=heartbeat_s,
            grace_period=grace_s,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=RETRIES),
        )
    return optuna.create_study(study_name=name, storage=storage, load_if_exists=True)


def enqueue(study: optuna.Study, cells: list[str], commit: str, allow_dirty: bool = False) -> int:
    """
    Put the cells not yet in the study into its queue, in order, and pin the study to ``commit``.

    :param allow_dirty: pin a commit with uncommitted changes to the package (``+dirty``): two such trees with the
        same commit may differ, so only for trying the engine out
    :return: how many were enqueued
    """
    if commit.endswith("+dirty") and not allow_dirty:
        raise RuntimeError(
            f"the checkout has uncommitted changes to the package ({commit}): commit them, so every worker runs the same code"
        )
    pinned = study.user_attrs.get("commit")
    if pinned is None:
        study.set_user_attr("commit", commit)
        study.set_user_attr("cells", cells)
    elif pinned != commit:
        raise RuntimeError(
            f"the grid {study.study_name!r} runs commit {pinned}, this checkout is {commit}: check it out, or start a new grid"
        )
    known = {trial.user_attrs.get(CELL) for trial in study.get_trials(deepcopy=False)}
    fresh = [cell for cell in cells if cell not in known]
    for cell in fresh:
        study.enqueue_trial({CELL: cell}, user_attrs={CELL: cell})
    return len(fresh)


def cell_counts(study: optuna.Study) -> dict[str, dict[str, int]]:
    """Per cell, its trials by state (``COMPLETE``, ``FAIL``, ...): a finished grid has one COMPLETE per cell."""
    counts: dict[str, dict[str, int]] = {}
    for trial in study.get_trials(deepcopy=False):
        cell = trial.user_attrs.get(CELL)
        if cell is not None:
            state = counts.setdefault(cell, {})
            state[trial.state.name] = state.get(trial.state.name, 0) + 1
    return counts


def work(study: optuna.Study, run_cell: Callable[[str], bool], commit: str, poll_s: float = 5.0) -> int:
    """
    Pull and run waiting cells until none is waiting or running (a running one may still die and come back).

    :param run_cell: runs one cell; False when it cannot run yet (an update-matched control whose reference has
        not finished): the cell goes back to the end of the queue
    :return: how many cells this worker ran
    """
    if study.user_attrs.get("commit") != commit:
        raise RuntimeError(f"the grid {study.study_name!r} runs commit {study.user_attrs.get('commit')}, this worker {commit}")
    ran = 0

    def objective(trial: optuna.Trial) -> float:
        nonlocal ran
        cell = trial.user_attrs.get(CELL)
        if cell is None:  # not one the grid enqueued: another worker took the last waiting trial first
            raise optuna.TrialPruned()
        trial.suggest_categorical(CELL, study.user_attrs["cells"])
        if not run_cell(cell):
            study.enqueue_trial({CELL: cell}, user_attrs={CELL: cell})  # its reference first: back into the queue
            time.sleep(poll_s)  # and give the reference time before this worker pulls it again
            raise optuna.TrialPruned()
        ran += 1
        return 0.0

    while True:
        with warnings.catch_warnings():  # experimental in Optuna's eyes since 2.9; the heartbeat's own mechanism
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # a dead worker's trial fails here, and the callback retries it
        states = [trial.state for trial in study.get_trials(deepcopy=False)]
        if TrialState.WAITING in states:
            study.optimize(objective, n_trials=1)
        elif TrialState.RUNNING in states:
            time.sleep(poll_s)
        else:
            return ran
