"""Sweeps: every run of a list that is not in the store yet is computed, then the lot is
read back as one tidy table.

>>> from replication.runs import spec, sweep
>>> specs = spec.grid("qlearning", scenario="learnable", seeds=[0, 1], episodes=1500,
...                   vary={"alpha": [0.7, 0.8]}, gamma=0.999)
>>> table = sweep.run_sweep(specs)    # the tidy per-episode table, config columns included

Runs are keyed (:mod:`replication.runs.spec`), so a rerun computes only what changed and
an interrupted sweep resumes where it stopped (:mod:`replication.runs.store`); where they
are computed is :mod:`replication.runs.executors`. Before anything is computed the sweep
checks every cached run (a copy that fails is quarantined and recomputed), the workers
setting, the Dask scheduler and that the runs directory can be written; a run another
process is computing (its key's lock is held) is waited for, not computed twice
(:mod:`replication.runs.claims`). A run is locked when its batch is handed to a worker and
unlocked once it is committed. A run computed by another code version (a Dask worker on
another checkout) is refused, not stored.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from replication import files, paths
from replication.runs import claims, executors, store, timing
from replication.runs import progress as _progress
from replication.runs.code_version import CODE_VERSION
from replication.runs.spec import RunSpec, validate
from replication.validation import SweepError

#: Environment variable the pipeline sets to the running notebook's name (progress lines).
LABEL_ENV = _progress.LABEL_ENV
#: Environment variable the pipeline sets to its run's id: each run this sweep commits
#: records it in ``run.json``, so the pipeline's physics floor counts its own runs only.
PIPELINE_ENV = "REPLICATION_PIPELINE"


def run_sweep(
    specs: Sequence[RunSpec],
    executor: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    label: str | None = None,
    address: str | None = None,
    client=None,
    root: str | Path | None = None,
    on_result: Callable[[RunSpec, Path], None] | None = None,
) -> pd.DataFrame:
    """Runs every spec not yet in the store and returns the tidy per-episode table.

    Args:
        specs: the runs (see :func:`replication.runs.spec.grid`), checked before anything
            runs.
        executor: ``local`` or ``dask``; default ``dask`` if ``DASK_SCHEDULER`` (or
            ``address``) is set, else ``local``.
        workers: local processes (default ``$REPLICATION_WORKERS``, else one per core);
            for ``dask`` without a scheduler, the size of the local cluster started.
        progress: one progress report for the sweep (runs done, iterations/s, time left):
            a bar in a terminal, plain lines in a log (:mod:`replication.runs.progress`).
            Run interactively, a sweep estimated to take long warns first.
        label: prefix of the progress lines (default: ``$REPLICATION_NOTEBOOK``).
        address: Dask scheduler address (default ``$DASK_SCHEDULER``).
        client: an existing ``dask.distributed.Client`` (implies ``dask``).
        root: the runs directory (default ``results/runs``).
        on_result: called as ``on_result(spec, run_dir)`` after each run is committed.

    Returns:
        One row per (run, episode): the columns of :data:`replication.train.COLUMNS`
        and the config columns of :attr:`RunSpec.columns`. ``attrs["sweep"]`` holds
        ``computed`` and ``cached`` keys, ``wall_time_s`` of this call, the summed
        ``iterations`` and the ``executor``.

    Raises:
        SweepError: a bad spec (before anything runs), or runs that failed (after the
            others were committed).
        SettingError: a bad ``REPLICATION_WORKERS``, or a Dask scheduler that does not
            answer (before anything runs).
        StorageError: runs to compute and a runs directory that cannot be written
            (before anything runs).
        BusyError: a run another process holds, and that process shows no sign of life
            (suspended) for :data:`replication.files.STALL_S` s.
    """
    clock = timing.SweepClock()
    specs = list(specs)
    validate(specs)
    kind = executors.resolve_executor(executor, address, client)
    root = Path(root) if root is not None else paths.runs(create=False)
    store.clean_stale(root)
    label = os.environ.get(LABEL_ENV, "") if label is None else label

    unique, todo = _plan(specs, root)
    where = executors.describe(kind, len(todo), workers, address, client)
    _before_compute(todo, kind, address, client, root, workers, progress)
    bar = _progress.Progress(label, len(unique), len(unique) - len(todo), progress, where)

    work = _Computation(root, bar, on_result, clock)

    def execute(remaining, start, handle) -> executors.Failures:
        if kind == "local":
            return executors.run_local(remaining, workers, handle, start)
        return executors.run_dask(remaining, address, client, workers, handle, start)

    t0 = time.perf_counter()
    try:
        work.run(todo, execute, progress)
    finally:
        bar.close()
    work.wall = time.perf_counter() - t0
    table = work.table(specs, unique, len(todo))
    table.attrs["sweep"]["executor"] = kind
    timing.record(
        work.clock, label, kind, len(work.computed), len(unique) - len(todo), work.pipeline
    )
    return table


def _before_compute(todo, kind, address, client, root: Path, workers, progress: bool) -> None:
    """What must hold before runs compute (a scheduler that answers, a writable store),
    and, for a sweep run by hand, the warning of one estimated to take long."""
    if not todo:
        return
    if kind == "dask" and client is None:
        executors.check_scheduler(address)
    files.ensure_writable(root, "runs")
    if progress and _progress.interactive():
        warning = _progress.long_run_warning(todo, executors.workers(workers))
        if warning:
            print(warning, flush=True)


def _plan(specs: Sequence[RunSpec], root: Path) -> tuple[dict[str, RunSpec], list[RunSpec]]:
    """The distinct runs by key, and those the store does not hold verified (a copy that
    fails its check is quarantined)."""
    unique: dict[str, RunSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    stored = {k for k, s in unique.items() if store.verified(root, s)}
    return unique, [s for k, s in unique.items() if k not in stored]


class _Computation:
    """The runs one sweep computes: each batch claimed as it goes to a worker
    (:func:`replication.runs.claims.claim`), each run committed and unlocked as it comes
    back, then the runs another process held waited for (and computed here if it did not
    finish them)."""

    def __init__(self, root: Path, bar: _progress.Progress, on_result, clock: timing.SweepClock):
        self.root, self.bar, self.on_result = root, bar, on_result
        self.held: dict[str, files.FileLock] = {}
        self.theirs: list[RunSpec] = []
        self.computed: list[str] = []
        self.failures: executors.Failures = []
        self.pipeline = os.environ.get(PIPELINE_ENV, "")
        self.wall = 0.0
        self.clock = clock  # batches out, runs back: the sweep's tail

    def start(self, batch: Sequence[RunSpec]) -> list[RunSpec]:
        """Locks the runs of a batch about to be computed; returns those to compute here."""
        taken, mine, busy = claims.claim(self.root, batch)
        self.held.update(taken)
        self.theirs.extend(busy)
        self.clock.submitted(s.key for s in mine)
        return mine

    def handle(self, spec: RunSpec, payload: Mapping[str, Any]) -> None:
        """Commits a computed run (refused if another code version computed it)."""
        code = payload["info"].get("code", CODE_VERSION)
        if code != CODE_VERSION:
            why = f"computed by code version {code}, not this checkout's {CODE_VERSION}"
            self.failures.append((spec, SweepError(f"{why} (a Dask worker on another checkout?)")))
            return
        # When this process committed it, and for which pipeline run (its physics floor).
        info = {**payload["info"], "committed_unix": time.time(), "pipeline": self.pipeline}
        run_dir = store.commit(self.root, spec, {**payload, "info": info})
        self.computed.append(spec.key)
        self.clock.committed(spec.key, info.get("workers"))
        if spec.key in self.held:  # another process waiting for this run may go on
            self.held.pop(spec.key).release()
        self.bar.update(spec, info)
        if self.on_result is not None:
            self.on_result(spec, run_dir)

    def table(self, specs: Sequence[RunSpec], unique: Mapping[str, RunSpec], n_todo: int):
        """The sweep's table, read back from the store (:func:`run_sweep`'s ``attrs``).

        Raises:
            SweepError: runs failed (the others were committed), each named.
        """
        if self.failures:
            lines = "\n".join(
                f"  {s.label} [{s.key}]: {type(e).__name__}: {e}" for s, e in self.failures
            )
            raise SweepError(
                f"{len(self.failures)} of {n_todo} runs failed (the others are saved):\n{lines}"
            )
        done_here = set(self.computed)
        table = store.load_table(specs, root=self.root)
        table.attrs["sweep"] = {
            "computed": self.computed,
            "cached": [k for k in unique if k not in done_here],  # here before, or by another
            "wall_time_s": self.wall,
            "iterations": int(table["length"].sum()) if len(table) else 0,
        }
        return table

    def run(self, todo: list[RunSpec], execute: Callable, progress: bool) -> None:
        """Computes ``todo`` with ``execute(remaining, start, handle)``, then what others held."""
        remaining = todo
        while remaining:
            try:
                self.failures += execute(remaining, self.start, self.handle)
            finally:
                for lk in self.held.values():
                    lk.release()
                self.held.clear()
            busy, self.theirs = self.theirs, []
            if busy and progress:
                print(
                    f"{self.bar.label}waiting for {len(busy)} runs another process is computing",
                    flush=True,
                )
            remaining = claims.wait_for(self.root, busy)  # those it did not finish, if any
