"""Sharing the work between processes: the run locks a sweep holds while it computes.

While a process computes a run it holds an advisory lock on
``runs/.replication-locks/<key>`` (:func:`replication.runs.store.lock`). A sweep claims a
batch's runs (:func:`claim`) when it hands the batch to a worker and releases each lock
once its run is committed, so the locks held -- and the files open -- are those of the
runs in flight, whatever the sweep's size. Runs another process holds are waited for
(:func:`wait_for`), not computed twice; a holder that shows no sign of life for
:data:`replication.files.STALL_S` s (suspended) ends the wait with an error naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from replication import files
from replication.runs.spec import RunSpec
from replication.runs.store import lock, verified


def claim(
    root: str | Path, specs: Sequence[RunSpec]
) -> tuple[dict[str, files.FileLock], list[RunSpec], list[RunSpec]]:
    """Takes the free locks of ``specs``' keys without waiting (the sweep claims each
    batch as it hands it to a worker, so the locks held are those of the runs in flight).

    Returns ``(held, mine, theirs)``: the locks taken (key -> lock), the runs to compute
    here (locked and still not stored), and the runs another process is computing. Runs
    that another process finished meanwhile are in neither list (their locks are freed).
    """
    held: dict[str, files.FileLock] = {}
    mine, theirs = [], []
    for spec in specs:
        lk = lock(root, spec.key)
        if not lk.acquire(blocking=False):
            theirs.append(spec)
        elif verified(root, spec):
            lk.release()
        else:
            held[spec.key] = lk
            mine.append(spec)
    return held, mine, theirs


def wait_for(root: str | Path, specs: Sequence[RunSpec]) -> list[RunSpec]:
    """Waits until no other process computes ``specs``; returns those still not stored
    (their computer stopped without finishing them). Holds no lock while it waits.

    Raises:
        BusyError: a run's holder showed no sign of life for
            :data:`replication.files.STALL_S` s (suspended?), naming it and the run.
    """
    missing = []
    for spec in specs:
        lk = lock(root, spec.key)
        lk.acquire(blocking=True, what=f"run {spec.label} [{spec.key}]")
        lk.release()
        if not verified(root, spec):
            missing.append(spec)
    return missing
