"""A real Dask cluster of separate processes on this machine, for as long as a command runs.

    python -m replication.runs.cluster --workers 2 -- python -m replication.pipeline --quick

starts ``dask scheduler --host 127.0.0.1`` on a free port and ``--workers`` processes of
``dask worker --nthreads 1`` (this interpreter's ``dask``: the project's venv), waits until
every worker has registered, runs the command with ``DASK_SCHEDULER`` set to the
scheduler's ``tcp://127.0.0.1:PORT``, and stops the cluster when the command ends, however
it ends (its exit status, Ctrl-C, SIGTERM or SIGHUP, the parent's death). Each Dask
process runs in its own process group, which is killed at the end (a worker's nanny and
the worker it started with it), and is told to end with this process
(``PR_SET_PDEATHSIG``), so no process outlives the cluster. Their logs go to a temporary
folder, named if the cluster fails to start.

:class:`Cluster` is the same as a context manager (the tests and ``bench/`` use it).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from replication import lifetime
from replication.runs.executors import DASK_ENV
from replication.validation import POSITIVE, SettingError

#: How long the scheduler and its workers may take to come up, s.
START_TIMEOUT_S = 120.0
#: How long a Dask process may take to end on SIGTERM before it is killed, s.
STOP_TIMEOUT_S = 10.0


def _free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tied() -> None:
    """In a Dask process before it starts: it ends when this process does."""
    lifetime.set_parent_death_signal(signal.SIGTERM)


class Cluster:
    """``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes on
    127.0.0.1, started on entry (once every worker has registered) and stopped on exit.

    Attributes:
        address: the scheduler's ``tcp://127.0.0.1:PORT``.
        procs: the Dask processes, scheduler first.
        logs: the folder of their logs (removed on exit unless the cluster failed to
            start, or ``keep_logs`` is set).
    """

    def __init__(self, workers: int = 2, timeout: float = START_TIMEOUT_S):
        self.workers = POSITIVE.check("workers", workers, SettingError, "argument")
        self.timeout = timeout
        self.address = ""
        self.procs: list[subprocess.Popen] = []
        self.logs = Path(tempfile.mkdtemp(prefix="replication-dask-"))
        self.keep_logs = False

    def _spawn(self, name: str, args: Sequence[str]) -> None:
        with open(self.logs / f"{name}.log", "wb") as log:
            self.procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "dask", *args],
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,  # its own process group, killed at the end
                    preexec_fn=_tied,
                )
            )

    def start(self) -> Cluster:
        """Starts the scheduler and the workers; returns once all have registered.

        Raises:
            SettingError: the cluster did not come up within ``timeout`` (the logs named).
        """
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        try:
            self._spawn("scheduler", ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                      "--no-dashboard"])  # fmt: skip
            for i in range(self.workers):
                self._spawn(f"worker-{i}", ["worker", self.address, "--host", "127.0.0.1",
                                            "--nthreads", "1", "--no-dashboard"])  # fmt: skip
            self._wait()
        except BaseException:
            self.keep_logs = True  # named in the error
            self.stop()
            raise
        return self

    def _wait(self) -> None:
        from dask.distributed import Client  # optional: heavy import

        deadline = time.monotonic() + self.timeout
        try:
            with Client(self.address, timeout=self.timeout) as client:
                client.wait_for_workers(self.workers, timeout=max(1.0, deadline - time.monotonic()))
        except (OSError, TimeoutError) as err:
            raise SettingError(
                f"the Dask cluster at {self.address} did not start {self.workers} workers "
                f"within {self.timeout:g} s ({type(err).__name__}: {err}); logs in {self.logs}"
            ) from None

    def stop(self) -> None:
        """Ends every Dask process's group: SIGTERM, then SIGKILL after a grace period."""
        for p in reversed(self.procs):  # the workers first, then the scheduler
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for p in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)  # the group: a nanny's worker too
            p.wait()
        if not self.keep_logs:
            shutil.rmtree(self.logs, ignore_errors=True)

    def __enter__(self) -> Cluster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _leave(signum: int, _frame) -> None:
    """SIGTERM / SIGHUP: leave through ``finally`` (the cluster is stopped there)."""
    raise SystemExit(128 + signum)


def run(command: Sequence[str], workers: int = 2) -> int:
    """Runs ``command`` with ``DASK_SCHEDULER`` pointing to a :class:`Cluster` of
    ``workers``; returns its exit status (130 on Ctrl-C)."""
    with Cluster(workers) as cluster:
        print(
            f"dask cluster: {cluster.address}, {workers} workers (logs {cluster.logs})", flush=True
        )
        child = subprocess.Popen(command, env={**os.environ, DASK_ENV: cluster.address})
        try:
            return child.wait()
        except KeyboardInterrupt:  # the child, in the terminal's group, got it too
            child.wait()
            return 130
        finally:
            if child.poll() is None:
                child.terminate()
                child.wait()
            print(f"dask cluster at {cluster.address} stopped", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``make cluster-replicate``)."""
    ap = argparse.ArgumentParser(
        prog="python -m replication.runs.cluster", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--workers", type=int, default=2, help="dask worker processes (1 thread each)")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- the command to run")
    args = ap.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        ap.error("no command given (after --)")
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _leave)
    if argv is None:
        lifetime.end_with_parent(signal.SIGTERM)
    return run(command, args.workers)


if __name__ == "__main__":
    sys.exit(main())
