"""Where a sweep's wall time went: its compute, and its tail (the wait on the last batch).

A sweep runs inside a notebook's kernel, a process of its own; under the pipeline
(``REPLICATION_PIPELINE`` set) each sweep writes one small JSON record,
``<results>/timings/<pipeline id>/<notebook>-<ns>-<pid>.json`` (atomically), which the
pipeline reads into its per-notebook breakdown (:mod:`replication.outputs.breakdown`).

The tail of a sweep is the time from the first worker going idle with no more work to hand
it (every batch submitted, fewer batches unfinished than workers) to its last run's
commit. With ``W`` workers and batches handed out a few at a time, a worker is busy
while a batch is unfinished, so the tail starts when, after the last submission, the
unfinished batches first number fewer than ``min(W, batches)``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from replication import files, paths

#: The folder of the results tree the sweeps' timing records go to.
TIMINGS = "timings"


def records_dir(pipeline: str, results: Path | None = None) -> Path:
    """The folder of one pipeline run's sweep records."""
    return (results or paths.results()) / TIMINGS / pipeline


class SweepClock:
    """The events of one sweep's computation: batches submitted and runs committed, in
    the order the sweep's process saw them (wall-clock times, ``time.time()``)."""

    def __init__(self) -> None:
        self.started_unix = time.time()
        self.events: list[tuple[float, str, frozenset[str]]] = []
        self.workers = 0

    def submitted(self, keys: Iterable[str]) -> None:
        """A batch of these run keys went to a worker (an empty one is not a batch)."""
        keys = frozenset(keys)
        if keys:
            self.events.append((time.time(), "submit", keys))

    def committed(self, key: str, workers: Any = 0) -> None:
        """A run came back and was committed; ``workers`` is the executor's number."""
        self.events.append((time.time(), "done", frozenset([key])))
        try:
            self.workers = max(self.workers, int(workers))
        except (TypeError, ValueError):
            pass

    def tail(self) -> tuple[float, float]:
        """``(compute_s, tail_s)``: the first submission to the last commit, and the part
        of it after the first worker went idle with no more work (0 without runs)."""
        subs = [i for i, e in enumerate(self.events) if e[1] == "submit"]
        if not subs:
            return 0.0, 0.0
        start, end = self.events[subs[0]][0], self.events[-1][0]
        n = max(1, min(self.workers or 1, len(subs)))
        open_: list[set[str]] = []
        idle = end
        for i, (t, kind, keys) in enumerate(self.events):
            if kind == "submit":
                open_.append(set(keys))
            else:
                for batch in open_:
                    batch -= keys
                open_ = [b for b in open_ if b]
            if i >= subs[-1] and len(open_) < n:
                idle = t
                break
        return end - start, end - idle


def record(
    clock: SweepClock,
    label: str,
    executor: str,
    computed: int,
    cached: int,
    pipeline: str,
) -> Path | None:
    """Writes the sweep's record for the pipeline run ``pipeline`` (its id; nothing when
    empty: a sweep outside a pipeline); returns its path."""
    if not pipeline:
        return None
    ended = time.time()
    compute, tail = clock.tail()
    rec = {
        "label": label,
        "pid": os.getpid(),
        "started_unix": clock.started_unix,
        "ended_unix": ended,
        "wall_s": ended - clock.started_unix,
        "compute_s": compute,
        "tail_s": tail,
        "executor": executor,
        "workers": clock.workers,
        "computed": computed,
        "cached": cached,
    }
    d = records_dir(pipeline)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{label or 'sweep'}-{time.time_ns()}-{os.getpid()}.json"
    return files.write_text(path, json.dumps(rec, indent=1, sort_keys=True))


def read(pipeline: str, label: str | None = None, results: Path | None = None) -> list[dict]:
    """The records of one pipeline run (of one notebook, if ``label``), by start time."""
    d = records_dir(pipeline, results)
    out: list[Mapping[str, Any]] = []
    for p in sorted(d.glob("*.json")) if d.is_dir() else []:
        if files.parse_temp(p.name):
            continue
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if label is None or rec.get("label") == label:
            out.append(rec)
    return sorted(out, key=lambda r: r.get("started_unix", 0.0))
