"""Provenance: the commit, the lock's hash, package versions, the machine, the sweep's and
the pipeline's timings, and the pipeline's physics floor, for the report.

The physics floor of a pipeline run is the time its runs' physics alone would take on
its workers: ``F = N x B / W``, with N the MuJoCo steps of the runs it computed (each
run counts its own, :attr:`replication.train.TrainResult.physics_steps`), B the time of
one bare ``mj_step`` measured in the same run (:func:`bare_step_us`) and W the workers.
``wall / F`` says how far the pipeline is from it.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import time
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
import pandas as pd

from replication import env, paths
from replication.agents import QLearningAgent, QLearningConfig
from replication.runs import executors, store

PACKAGES = (
    "mujoco",
    "dm-control",
    "numpy",
    "scipy",
    "torch",
    "pandas",
    "pyarrow",
    "matplotlib",
    "seaborn",
    "scikit-fuzzy",
    "control",
    "rerun-sdk",
    "papermill",
    "jupytext",
    "dask",
    "distributed",
)


#: What "uncommitted changes" looks at: the repository but for the outputs being written.
CODE_PATHSPEC: tuple[str, ...] = (".", ":(exclude)results")


def _git(*args: str) -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(paths.REPO_ROOT), *args], capture_output=True, text=True, timeout=10
        )
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def provenance(
    seeds: Sequence[int] = (),
    runs: pd.DataFrame | None = None,
    pipeline: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Commit, lock hash, package versions, machine, and the sweep's wall time and speed."""
    commit = _git("rev-parse", "HEAD")
    # Uncommitted changes to the code, not to results/ (the pipeline itself is rewriting it).
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHSPEC))
    lock = paths.ENVIRONMENT_LOCK
    versions = {}
    for p in PACKAGES:
        try:
            versions[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            versions[p] = "not installed"
    out: dict[str, Any] = {
        "git_commit": (commit or "unknown") + (" (uncommitted changes)" if dirty else ""),
        "environment_lock_sha256": hashlib.sha256(lock.read_bytes()).hexdigest()
        if lock.is_file()
        else "missing",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "seeds": list(seeds),
        "packages": versions,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
    }
    if runs is not None and len(runs):
        wall = float(pd.to_numeric(runs.get("wall_time_s"), errors="coerce").sum())
        its = int(pd.to_numeric(runs.get("iterations"), errors="coerce").fillna(0).sum())
        out["sweep"] = {
            "runs": int(len(runs)),
            "compute_time_s": wall,
            "iterations": its,
            "iterations_per_s": its / wall if wall > 0 else math.nan,
            "hosts": sorted(set(map(str, runs.get("host", pd.Series(dtype=str)).dropna()))),
        }
    if pipeline:
        out["pipeline"] = dict(pipeline)
        fl = floor(pipeline)
        if fl is not None:
            out["floor"] = fl
    return out


#: What a recorded episode start holds: everything the next step depends on (the solver's
#: warm start included, so that a replay is the recorded physics bit for bit).
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def recorded_physics(scenario: str, iterations: int):
    """The physics a Q-learning run (the paper's learner and defaults, seed 0) simulates in
    its first ``iterations`` iterations, as data a bare loop can replay.

    Returns ``(e, episodes, zero)``: the environment, a list of ``(start state, servo
    target of every physics step, end qpos)`` per finished episode, and whether each step
    starts from zeroed velocities (the velocity reset of the authors' Gazebo world, whose
    steps are recorded one by one, its drawn number per iteration).
    """
    e = env.load(scenario, seed=0)
    data, world, m = e.physics.data, e.world, e.physics.model.ptr
    episodes: list[tuple[np.ndarray, list[float], np.ndarray]] = []
    current: list = []  # [start, targets] of the episode running
    advance, reset = e.advance, e.reset_reading

    def recorded_reset():
        if current:
            episodes.append((current[0], current[1], data.qpos.copy()))
            current.clear()
        r = reset()  # (a reset's own steps, a wait, are not recorded)
        state = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, data.ptr, state, _STATE)
        current.extend([state, []])
        return r

    if world is None:

        def recorded_advance(v):
            out = advance(v)
            current[1].extend([float(data.ctrl[0])] * e.scenario.control_period)
            return out

        e.advance = recorded_advance
    else:
        run = world.run

        def recorded_run(n):  # the world's n steps, one at a time: the same steps
            for _ in range(n):
                run(1)
                if current:
                    current[1].append(float(data.ctrl[0]))

        world.run = recorded_run
        e.advance = lambda v: advance(v)  # a wrapper: the Python loop, which calls run
    e.reset_reading = recorded_reset
    agent = QLearningAgent(QLearningConfig(), np.random.default_rng(0), e.scenario.max_iterations)
    episode = 0
    while sum(len(t) for _, t, _ in episodes) < iterations:
        agent.run_episode(e, episode, 1500)
        episode += 1
    return e, episodes, world is not None and world.velocity_reset


def replay(e, episodes, zero: bool) -> float:
    """Replays recorded physics (:func:`recorded_physics`) with ``mj_step`` alone: per
    step the servo target, zeroed ``qvel`` if ``zero``; returns the seconds it took."""
    data = e.physics.data
    m, d, step, ctrl, qvel = e.physics.model.ptr, data.ptr, mujoco.mj_step, data.ctrl, data.qvel
    t0 = time.perf_counter()
    for start, targets, _ in episodes:
        mujoco.mj_setState(m, d, start, _STATE)
        for c in targets:
            ctrl[0] = ctrl[1] = c
            if zero:
                qvel.fill(0.0)
            step(m, d)
    return time.perf_counter() - t0


def bare_step_us(scenario: str = "learnable", iterations: int = 40_000, rounds: int = 3) -> float:
    """B: microseconds per bare ``mj_step`` of a scenario's model, measured now, on the
    kind of physics training simulates: :func:`recorded_physics` replayed by
    :func:`replay` (as ``bench/train_speed.py``'s bare loop does) ``rounds`` times, the
    fastest round counting (a floor). In the authors' Gazebo world that is its own
    physics: every step from zeroed velocities, its drawn steps per iteration. About a
    second.
    """
    e, episodes, zero = recorded_physics(scenario, iterations)
    n = sum(len(t) for _, t, _ in episodes)
    return min(replay(e, episodes, zero) for _ in range(rounds)) / n * 1e6


def floor(log: Mapping[str, Any], wall_s: float | None = None, root=None) -> dict | None:
    """The physics floor of the pipeline run a log describes (None without a measured B).

    N sums ``physics_steps`` over the runs committed since the pipeline started; W is the
    executors' number of workers they report (else the local default); ``wall_s``
    defaults to the time since the pipeline started.
    """
    b = log.get("bare_step_us")
    started = log.get("started_unix")
    if b is None or started is None:
        return None
    infos = store.committed_since(float(started), root)
    n = sum(int(i.get("physics_steps", 0)) for i in infos)
    w = max((int(i.get("workers", 0)) for i in infos), default=0) or executors.workers(None)
    wall = float(wall_s) if wall_s is not None else time.time() - float(started)
    f = n * float(b) * 1e-6 / w
    return {
        "floor_s": f,
        "physics_steps": n,
        "bare_step_us": float(b),
        "workers": w,
        "wall_s": wall,
        "wall_over_floor": wall / f if f > 0 else math.nan,
        "runs": len(infos),
    }


def floor_line(fl: Mapping[str, Any]) -> str:
    """``physics floor: F s (N physics steps x B us per bare step / W workers); wall/floor: R``,
    or, when this pipeline run computed no run (every run cached), a line that says so."""
    if not fl["physics_steps"]:
        return (
            "physics floor: none (every run was cached: this pipeline run computed no "
            f"physics; wall {fl['wall_s']:.0f} s)"
        )
    return (
        f"physics floor: {fl['floor_s']:.0f} s ({fl['physics_steps']:,} physics steps × "
        f"{fl['bare_step_us']:.2f} µs per bare step ÷ {fl['workers']} workers); "
        f"wall/floor: {fl['wall_over_floor']:.2f}"
    )


def read_pipeline_log() -> dict[str, Any]:
    """The timings :mod:`replication.pipeline` wrote so far (empty if none)."""
    p = paths.pipeline_log()
    try:
        return json.loads(p.read_text()) if p.is_file() else {}
    except json.JSONDecodeError:
        return {}
