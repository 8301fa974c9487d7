"""Where runs are computed: in this process, on a local process pool, or on Dask.

:func:`compute` trains one run and returns its files' bytes; it is what every executor
calls, in whatever process. ``local`` runs on a ``ProcessPoolExecutor`` (``spawn``
context) with one worker per core, or in-process when there is a single run or a single
worker; ``dask`` submits to ``dask.distributed.Client(address)``, the address from
``DASK_SCHEDULER`` (e.g. ``tcp://10.0.0.5:8786``) unless given, or to a local cluster.
With ``DASK_SCHEDULER`` set, the default executor is ``dask``. Specs cross a process
boundary as plain data (:meth:`RunSpec.to_dict`).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from replication import train
from replication.runs.spec import RunSpec
from replication.validation import Choice, SweepError

#: Environment variable naming a Dask scheduler (``tcp://host:port``).
DASK_ENV = "DASK_SCHEDULER"
#: Environment variable with the default number of local worker processes.
WORKERS_ENV = "REPLICATION_WORKERS"
EXECUTORS = ("local", "dask")
#: Serialises training inside one process: torch's global generator seeds the initial
#: weights, so two DQN runs in threads of one Dask worker would race for it.
_TRAIN_LOCK = threading.Lock()

#: What an executor reports back: (spec, error) for each run that failed.
Failures = list[tuple[RunSpec, BaseException]]


def compute(spec: Mapping[str, Any] | RunSpec) -> dict[str, Any]:
    """Trains one run and returns its files' bytes; runs in a worker (picklable).

    Returns:
        ``{"key", "files": {name: bytes}, "info": {...}}``; ``meta.json`` is among the
        files and is written last by :func:`replication.runs.store.commit`.
    """
    spec = spec if isinstance(spec, RunSpec) else RunSpec.from_dict(spec)
    with _TRAIN_LOCK:
        t0 = time.perf_counter()
        result = train.run(spec.agent, spec.scenario, spec.episodes, spec.seed)
        wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="replication-run-") as tmp:
        result.save(tmp)
        files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file()}
    iterations = int(result.table["length"].sum())
    info = {
        "key": spec.key,
        "label": spec.label,
        "wall_time_s": wall,
        "iterations": iterations,
        "iterations_per_s": iterations / wall if wall > 0 else math.nan,
        "episodes_run": int(len(result.table)),
        "diverged_at": result.diverged_at,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "finished_unix": time.time(),
    }
    return {"key": spec.key, "files": files, "info": info}


def resolve_executor(executor: str | None, address: str | None, client) -> str:
    """``local`` or ``dask``: ``dask`` with a client, a scheduler address or
    ``$DASK_SCHEDULER``, else ``local`` (unless named)."""
    if client is not None:
        return "dask"
    if executor is None or executor == "":
        return "dask" if (address or os.environ.get(DASK_ENV)) else "local"
    return Choice(EXECUTORS).check("executor", executor, SweepError, "argument")


def workers(n: int | None) -> int:
    """``n``, else ``$REPLICATION_WORKERS``, else one per core."""
    if n:
        return int(n)
    env = os.environ.get(WORKERS_ENV, "").strip()
    return int(env) if env.isdigit() and int(env) > 0 else (os.cpu_count() or 1)


def describe(kind: str, n_todo: int, n_workers: int | None, address: str | None, client) -> str:
    """Where the runs go, for the progress line (empty when nothing is to compute)."""
    if not n_todo:
        return ""
    if kind == "local":
        n = max(1, min(workers(n_workers), n_todo))
        return f" on {n} local process{'es' if n > 1 else ''}"
    target = address or os.environ.get(DASK_ENV) or ("client" if client else "local cluster")
    return f" on dask ({target})"


def run_local(todo: list[RunSpec], n_workers: int | None, handle: Callable) -> Failures:
    """Computes ``todo`` in this process or on a local pool; ``handle(spec, payload)``
    is called in this process as each run finishes."""
    failures: Failures = []
    n = max(1, min(workers(n_workers), len(todo)))
    if n == 1:
        for spec in todo:
            try:
                payload = compute(spec)
            except Exception as err:  # noqa: BLE001 - collected and re-raised by the sweep
                failures.append((spec, err))
                continue
            handle(spec, payload)
        return failures
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
        pending = {pool.submit(compute, spec.to_dict()): spec for spec in todo}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    spec = pending.pop(fut)
                    err = fut.exception()
                    if err is not None:
                        failures.append((spec, err))
                    else:
                        handle(spec, fut.result())
        except BaseException:
            for fut in pending:
                fut.cancel()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return failures


def run_dask(
    todo: list[RunSpec], address: str | None, client, n_workers: int | None, handle: Callable
) -> Failures:
    """Computes ``todo`` on Dask (a client, a scheduler address, or a local cluster)."""
    from dask.distributed import Client, LocalCluster, as_completed  # optional: heavy import

    failures: Failures = []
    with contextlib.ExitStack() as stack:
        if client is None:
            address = address or os.environ.get(DASK_ENV)
            if address:
                client = stack.enter_context(Client(address))
            else:  # no scheduler named: a local cluster, one single-threaded worker per core
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=workers(n_workers),
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                    )
                )
                client = stack.enter_context(Client(cluster))
        futures = [
            client.submit(compute, spec.to_dict(), key=f"replication-run-{spec.key}", pure=False)
            for spec in todo
        ]
        by_key = {f.key: spec for f, spec in zip(futures, todo, strict=True)}
        try:
            for fut in as_completed(futures):
                spec = by_key[fut.key]
                if fut.status == "error":
                    failures.append((spec, fut.exception()))
                else:
                    handle(spec, fut.result())
        except BaseException:
            client.cancel(futures)
            raise
    return failures


class Progress:
    """One line per finished run (logs, notebooks), or a tqdm bar on a terminal."""

    def __init__(self, label: str, total: int, cached: int, enabled: bool, where: str):
        self.label = f"[{label}] " if label else ""
        self.total, self.cached, self.done = total, cached, cached
        self.enabled = enabled
        self.bar = None
        if not enabled:
            return
        todo = total - cached
        print(
            f"{self.label}sweep: {total} runs, {cached} cached, {todo} to compute{where}",
            flush=True,
        )
        if todo and sys.stderr.isatty():
            self.bar = tqdm(
                total=total, initial=cached, desc=self.label.strip() or "sweep", unit="run"
            )

    def update(self, spec: RunSpec, info: Mapping[str, Any]) -> None:
        """One more run finished."""
        self.done += 1
        if not self.enabled:
            return
        msg = f"{spec.label}: {info['wall_time_s']:.1f} s, {info['iterations_per_s']:.0f} it/s"
        if self.bar is not None:
            self.bar.set_postfix_str(msg[-60:])
            self.bar.update(1)
        else:
            print(f"{self.label}{self.done}/{self.total} done: {msg}", flush=True)

    def close(self) -> None:
        """Closes the bar, if any."""
        if self.bar is not None:
            self.bar.close()
