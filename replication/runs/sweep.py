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
process is computing (its key's lock is held) is waited for, not computed twice.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from replication import files, paths
from replication.runs import executors, store
from replication.runs.spec import RunSpec, validate
from replication.validation import SweepError

#: Environment variable the pipeline sets to the running notebook's name (progress lines).
LABEL_ENV = "REPLICATION_NOTEBOOK"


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
        progress: one progress bar for the sweep (runs done, iterations/s, time left).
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
    """
    specs = list(specs)
    validate(specs)
    kind = executors.resolve_executor(executor, address, client)
    root = Path(root) if root is not None else paths.runs(create=False)
    store.clean_stale(root)
    label = os.environ.get(LABEL_ENV, "") if label is None else label

    unique: dict[str, RunSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    cached = [k for k, s in unique.items() if store.verified(root, s)]
    todo = [s for k, s in unique.items() if k not in set(cached)]
    where = executors.describe(kind, len(todo), workers, address, client)
    if todo:
        if kind == "dask" and client is None:
            executors.check_scheduler(address)
        files.ensure_writable(root, "runs")
    # Under the pipeline (its notebook's name set), a text bar: it goes to make's stderr.
    text = bool(os.environ.get(LABEL_ENV))
    bar = executors.Progress(label, len(unique), len(cached), progress, where, text)

    computed: list[str] = []
    held: dict[str, files.FileLock] = {}

    def handle(spec: RunSpec, payload: Mapping[str, Any]) -> None:
        # When this process committed it (the pipeline's floor counts the runs it computed).
        payload = {**payload, "info": {**payload["info"], "committed_unix": time.time()}}
        run_dir = store.commit(root, spec, payload)
        computed.append(spec.key)
        if spec.key in held:  # another process waiting for this run may go on
            held.pop(spec.key).release()
        bar.update(spec, payload["info"])
        if on_result is not None:
            on_result(spec, run_dir)

    t0 = time.perf_counter()
    failures: executors.Failures = []
    remaining = todo
    try:
        while remaining:
            taken, mine, theirs = store.claim(root, remaining)
            held.update(taken)
            try:
                if mine and kind == "local":
                    failures += executors.run_local(mine, workers, handle)
                elif mine:
                    failures += executors.run_dask(mine, address, client, workers, handle)
            finally:
                for lk in held.values():
                    lk.release()
                held.clear()
            if theirs and progress:
                print(
                    f"{bar.label}waiting for {len(theirs)} runs another process is computing",
                    flush=True,
                )
            remaining = store.wait_for(root, theirs)  # those it did not finish, if any
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    cached = [k for k in unique if k not in set(computed)]  # here before, or by another
    if failures:
        lines = "\n".join(f"  {s.label} [{s.key}]: {type(e).__name__}: {e}" for s, e in failures)
        raise SweepError(
            f"{len(failures)} of {len(todo)} runs failed (the others are saved):\n{lines}"
        )

    table = store.load_table(specs, root=root)
    table.attrs["sweep"] = {
        "computed": computed,
        "cached": cached,
        "wall_time_s": wall,
        "iterations": int(table["length"].sum()) if len(table) else 0,
        "executor": kind,
    }
    return table
