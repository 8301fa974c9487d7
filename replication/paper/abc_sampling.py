"""A reproducible pyabc sampler: every evaluation seeded from its number, on any executor.

pyabc's parallel samplers (``MulticoreEvalParallelSampler``, ``DaskDistributedSampler``)
keep the first ``n`` accepted particles in the order the evaluations were started, which
removes the bias toward fast simulations; but each worker reseeds numpy from the
operating system (``np.random.seed()`` in their work functions), so two runs with one
seed differ. :class:`SeededSampler` keeps their rule and fixes the seeds: evaluation
``i`` of generation ``t`` draws its particle (pyabc samples the prior and its proposals
from numpy's global generator) after ``np.random.seed`` with a seed made from
``(seed, t, i)``, and the generation is the evaluations ``0 ... k`` up to the ``n``-th
accepted one, in order. Which worker ran which evaluation, and how many workers there
were, changes nothing.

The evaluations go out in rounds of ``batch`` per worker to an executor with ``submit``
(a local process pool, a ``dask.distributed.Client``, or this process); a round that
finds the ``n``-th acceptance ends the generation, the rest of it unused.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import random
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor

import cloudpickle
import numpy as np
import pyabc

from replication import lifetime
from replication.runs import executors

#: Evaluations per task sent to a worker (a simulation takes a fraction of a second).
BATCH = 4
#: Tasks per worker in each round.
TASKS_PER_WORKER = 2
#: At most this many local processes.
MAX_LOCAL_WORKERS = 2


def evaluation_seed(seed: int, t: int, i: int) -> int:
    """The numpy seed of evaluation ``i`` of generation ``t`` (``t = -1``: pyabc's
    calibration sample) in a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, t + 1, i]).generate_state(1)[0])


def evaluate(simulate_one: bytes, seeds: list[int]) -> list:
    """Runs pyabc's ``simulate_one`` (pickled) once per seed, numpy and ``random`` seeded
    with it first; returns the particles in order."""
    fn = cloudpickle.loads(simulate_one)
    out = []
    for s in seeds:
        np.random.seed(s)
        random.seed(s)
        out.append(fn())
    return out


class InProcess:
    """An executor that runs each task at once, in this process (one worker)."""

    def submit(self, fn, *args) -> Future:
        """Runs ``fn(*args)``; returns a finished future."""
        fut: Future = Future()
        fut.set_result(fn(*args))
        return fut


class SeededSampler(pyabc.sampler.Sampler):
    """pyabc's evaluation-ordered sampling with every evaluation seeded (module docstring).

    Args:
        executor: anything with ``submit(fn, *args)`` returning a future.
        workers: how many tasks it runs at once.
        seed: the run's seed.
        batch: evaluations per task.
    """

    def __init__(self, executor, workers: int, seed: int, batch: int = BATCH):
        super().__init__()
        self.executor, self.workers, self.seed, self.batch = executor, workers, seed, batch

    def sample_until_n_accepted(
        self, n, simulate_one, t, *, max_eval=np.inf, all_accepted=False, ana_vars=None
    ):
        """The evaluations ``0 ... k`` of generation ``t``, ``k`` its ``n``-th acceptance."""
        blob = cloudpickle.dumps(simulate_one)
        particles: list = []
        accepted = 0
        while accepted < n:
            start = len(particles)
            tasks = []
            for j in range(self.workers * TASKS_PER_WORKER):
                ids = range(start + j * self.batch, start + (j + 1) * self.batch)
                seeds = [evaluation_seed(self.seed, t, i) for i in ids]
                tasks.append(self.executor.submit(evaluate, blob, seeds))
            for task in tasks:
                for p in task.result():
                    if accepted < n:
                        particles.append(p)
                        accepted += bool(p.accepted)
        sample = self._create_empty_sample()
        for p in particles:
            sample.append(p)
        self.nr_evaluations_ = len(particles)
        return sample


@contextlib.contextmanager
def executor(workers: int | None = None) -> Iterator[tuple[object, int]]:
    """(an executor, how many tasks it runs at once): a ``dask.distributed.Client`` when
    ``DASK_SCHEDULER`` names a scheduler, else a pool of up to :data:`MAX_LOCAL_WORKERS`
    local processes (``workers``, else ``REPLICATION_WORKERS``, else one per core), or this
    process for one. Closed on leaving.

    Raises:
        SettingError: a bad ``REPLICATION_WORKERS`` or an unreachable scheduler.
    """
    address = executors.check_scheduler()
    if address:
        from dask.distributed import Client  # optional: heavy import

        with Client(address, timeout=executors.DASK_TIMEOUT_S) as client:
            yield client, executors.dask_workers(client)
        return
    n = min(executors.workers(workers), MAX_LOCAL_WORKERS)
    if n == 1:
        yield InProcess(), 1
        return
    ctx = multiprocessing.get_context("fork")  # the parent's imports and compiled loops
    life = {"initializer": lifetime.die_with_parent, "initargs": (os.getpid(),)}
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, **life) as pool:
        yield pool, n


def run_all(pool, workers: int, fn, args: list[tuple]) -> list:
    """``fn(*a)`` for each ``a`` of ``args`` on an :func:`executor`, in order."""
    per_task = max(1, math.ceil(len(args) / (workers * TASKS_PER_WORKER)))
    chunks = [args[i : i + per_task] for i in range(0, len(args), per_task)]
    tasks = [pool.submit(_starmap, fn, chunk) for chunk in chunks]
    return [r for task in tasks for r in task.result()]


def _starmap(fn, args: list[tuple]) -> list:
    return [fn(*a) for a in args]
