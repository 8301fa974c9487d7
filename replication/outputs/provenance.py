"""Provenance: the commit, the lock's hash, package versions, the machine, and the sweep's
and the pipeline's timings, for the report."""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import math
import os
import platform
import subprocess
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from replication import paths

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
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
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
    return out


def read_pipeline_log() -> dict[str, Any]:
    """The timings :mod:`replication.pipeline` wrote so far (empty if none)."""
    p = paths.pipeline_log()
    try:
        return json.loads(p.read_text()) if p.is_file() else {}
    except json.JSONDecodeError:
        return {}
