"""Provenance: the commit, the lock's hash, package versions, the machine, the sweep's and
the pipeline's timings, and the pipeline's physics floor, for the report.

The physics floor of a pipeline run is the time its runs' physics alone would take on
its workers: ``F = N x B / W``, with N the MuJoCo steps of the runs it computed (each
run counts its own, :attr:`replication.train.TrainResult.physics_steps`), B the time of
one bare physics step measured in the same run by the compiled replay of
:func:`replication.speed.bare_step_us`, and W the workers.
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

import pandas as pd

from replication import paths
from replication.runs import executors, store
from replication.runs.code_version import CODE_VERSION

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


def floor(log: Mapping[str, Any], wall_s: float | None = None, root=None) -> dict | None:
    """The physics floor of the pipeline run a log describes (None without a measured B).

    N sums ``physics_steps`` over the runs this pipeline run committed: since it started,
    of this code version, recording its ``pipeline_id`` (a run another pipeline, or
    another checkout, committed meanwhile is not counted; a ``run.json`` the run's
    meta.json does not vouch for is skipped). W is the executors' number of workers they
    report (else the local default); ``wall_s`` defaults to the time since it started.
    """
    b = log.get("bare_step_us")
    started = log.get("started_unix")
    if b is None or started is None:
        return None
    infos = store.committed_since(
        float(started), root, code=CODE_VERSION, pipeline=log.get("pipeline_id")
    )
    n = sum(int(i.get("physics_steps", 0)) for i in infos)
    w = max((_count(i.get("workers")) for i in infos), default=0) or executors.workers(None)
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


def _count(value: Any) -> int:
    """A non-negative integer a run recorded, else 0."""
    try:
        return max(0, int(value))
    except (TypeError, ValueError):
        return 0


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
