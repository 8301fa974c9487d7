"""The local process pool: workers that start from the package and end with their parent.

Python's ``spawn`` start method runs the parent's ``__main__`` script again in every
worker (as ``__mp_main__``), so a script that calls a sweep without an
``if __name__ == "__main__":`` guard would start that sweep again in each worker, find
its runs locked by the parent and wait forever. The workers here are ``spawn`` processes
that are told nothing about the parent's ``__main__`` (:class:`PackageContext`): they
import only the package, whatever started the sweep (a script, a notebook kernel, the
README's snippet).

Each worker first ignores Ctrl-C (the process that started the pool handles it) and ties
itself to its parent (:func:`replication.lifetime.die_with_parent`). :func:`run_batches`
hands the pool at most :data:`IN_FLIGHT` batches per worker at a time, each passed through
``start`` just before it is submitted (the sweep locks its runs there), and kills the
workers if it is interrupted, so none goes on computing.

The pool is kept warm: a process starts it once, at its first sweep that needs one, and
every later sweep of the same number of workers reuses it, so the workers' imports (torch,
MuJoCo, dm_control) and the compiled loops' loading are paid once per process (a notebook
kernel, a script), not once per sweep. It is closed at exit (:func:`close`), replaced when
another number of workers is asked for, and dropped when it breaks (a worker killed) or
its sweep is interrupted. A worker keeps nothing from one batch to the next that decides
a number: each batch builds its environments and learners from its specs.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing.context
import multiprocessing.popen_spawn_posix
import os
import signal
import sys
import types
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from replication import lifetime

#: Batches handed to the pool per worker at a time (one computing, one queued): the runs
#: claimed, and their lock files open, are those of at most this many batches per worker.
IN_FLIGHT = 2


@contextlib.contextmanager
def _main_hidden() -> Iterator[None]:
    """While a worker is prepared, ``__main__`` is an empty module: the worker is given
    no script to run and no module to import as its main."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


class _PackagePopen(multiprocessing.popen_spawn_posix.Popen):
    def __init__(self, process_obj):
        with _main_hidden():
            super().__init__(process_obj)


class _PackageProcess(multiprocessing.context.SpawnProcess):
    @staticmethod
    def _Popen(process_obj):  # noqa: N802 - multiprocessing's name
        return _PackagePopen(process_obj)


class PackageContext(multiprocessing.context.SpawnContext):
    """The ``spawn`` context, but its processes never run or import the parent's
    ``__main__``; it keeps the processes it started (:attr:`started`)."""

    def __init__(self):
        super().__init__()
        self.started: list[multiprocessing.Process] = []

    def Process(self, *args, **kwargs):  # noqa: N802 - multiprocessing's name
        """A new worker process (not started)."""
        p = _PackageProcess(*args, **kwargs)
        self.started.append(p)
        return p

    def kill(self) -> None:
        """Kills every process this context started that is still running."""
        for p in self.started:
            with contextlib.suppress(Exception):
                if p.is_alive():
                    p.kill()


def _worker_start(parent: int) -> None:
    """A worker's first act: leave Ctrl-C to the parent, and end with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    lifetime.die_with_parent(parent)


@dataclass
class WarmPool:
    """A process pool kept for later sweeps, with the context that started its workers."""

    workers: int
    executor: ProcessPoolExecutor
    context: PackageContext
    owner: int  # the pid of the process that started it (a forked child starts its own)
    sweeps: int = 0  # how many sweeps it has served


_warm: WarmPool | None = None


def warm(n: int) -> WarmPool:
    """This process's pool of ``n`` workers: the warm one when it has ``n``, else a new one
    (the old one closed first)."""
    global _warm
    if _warm is not None and _warm.owner != os.getpid():
        _warm = None  # a forked child's copy of its parent's pool: not ours to use or close
    if _warm is not None and _warm.workers == n:
        return _warm
    close()
    ctx = PackageContext()
    life = {"initializer": _worker_start, "initargs": (os.getpid(),)}
    executor = ProcessPoolExecutor(max_workers=n, mp_context=ctx, **life)
    _warm = WarmPool(n, executor, ctx, os.getpid())
    return _warm


def current() -> WarmPool | None:
    """The warm pool of this process, if there is one."""
    return _warm


def close(kill: bool = False) -> None:
    """Closes the warm pool, if any: its workers finish and exit (``kill``: at once)."""
    global _warm
    w, _warm = _warm, None
    if w is None or w.owner != os.getpid():
        return
    if kill:
        w.context.kill()
    w.executor.shutdown(wait=not kill, cancel_futures=True)


atexit.register(close)


def run_batches(
    fn: Callable[[list[Any]], Any],
    work: Sequence[Sequence[Any]],
    n: int,
    start: Callable[[Sequence[Any]], Sequence[Any]],
    done: Callable[[Sequence[Any], Any, BaseException | None], None],
    encode: Callable[[Any], Any] = lambda x: x,
) -> None:
    """Runs ``fn([encode(item)...])`` for each batch of ``work`` on the warm pool of ``n``
    workers (:func:`warm`).

    Each batch goes through ``start`` just before it is submitted (what it returns is
    what runs; an empty batch is skipped), at most :data:`IN_FLIGHT` x ``n`` at a time, and
    ``done(batch, result, error)`` is called in this process as each finishes. If this
    process is interrupted meanwhile, the workers are killed (and the pool dropped) before
    the error goes on; a pool that broke (a worker died) is dropped after its sweep.
    """
    w = warm(n)
    w.sweeps += 1
    queue = deque(work)
    pending: dict[Future, Sequence[Any]] = {}
    broken = False

    def submit(args: list[Any]) -> Future:
        nonlocal w
        try:
            return w.executor.submit(fn, args)
        except BrokenProcessPool:
            if pending:  # it broke during this sweep: the error goes on
                raise
            close(kill=True)  # it broke while it waited (a worker killed): a new one
            w = warm(n)
            w.sweeps += 1
            return w.executor.submit(fn, args)

    def fill() -> None:
        while queue and len(pending) < IN_FLIGHT * n:
            batch = start(queue.popleft())
            if batch:
                pending[submit([encode(item) for item in batch])] = batch

    try:
        fill()
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                batch = pending.pop(fut)
                err = fut.exception()
                broken = broken or isinstance(err, BrokenProcessPool)
                done(batch, None if err is not None else fut.result(), err)
            fill()
    except BaseException:
        close(kill=True)
        raise
    if broken:
        close(kill=True)
