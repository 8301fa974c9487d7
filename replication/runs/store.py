"""The run store: one directory per run key, written atomically, read back as tables.

Each finished run is a directory ``results/runs/<key>/`` holding ``spec.json``,
``run.json`` (timing, host), ``episodes.parquet``, ``state.npz`` or ``state.pt`` and
``meta.json``, written last. It is written into a temporary sibling
``.tmp-<key>-<host>-<pid>-*`` and renamed into place, so a run directory is either
complete or absent; an interrupted sweep leaves at most temporary directories, which
:func:`clean_stale` removes. Only the process that called the sweep writes here (workers
return bytes), so a Dask cluster needs no shared filesystem.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from replication import paths
from replication.agents import GreedyDQN, GreedyQTable
from replication.runs.code_version import CODE_VERSION
from replication.runs.spec import RunSpec
from replication.train import load_state as _load_state
from replication.validation import ReplicationError, SweepError

#: A run directory is complete once this file exists (``TrainResult.save`` writes it last).
COMPLETE_MARKER = "meta.json"
_TMP_PREFIX = ".tmp-"
#: Temporary directories of other hosts are removed once older than this, s.
_STALE_SECONDS = 24 * 3600.0


def is_complete(run_dir: Path) -> bool:
    """True once a run directory holds its completion marker (meta.json)."""
    return (Path(run_dir) / COMPLETE_MARKER).is_file()


def _root(root: str | Path | None, create: bool = False) -> Path:
    return Path(root) if root is not None else paths.runs(create=create)


def run_dir(spec: RunSpec, root: str | Path | None = None) -> Path:
    """The directory of a run (whether or not it exists yet)."""
    return _root(root) / spec.key


# --- writing ------------------------------------------------------------------------------
def _tmp_name(key: str) -> str:
    return f"{_TMP_PREFIX}{key}-{socket.gethostname()}-{os.getpid()}-"


def _write_files(directory: Path, spec: RunSpec, payload: Mapping[str, Any]) -> None:
    """spec.json, run.json, the data files, then meta.json last."""
    (directory / "spec.json").write_text(
        json.dumps(
            {"spec": spec.to_dict(), "config": spec.config, "key": spec.key},
            indent=2,
            sort_keys=True,
        )
    )
    (directory / "run.json").write_text(json.dumps(payload["info"], indent=2, sort_keys=True))
    files = payload["files"]
    for name in sorted(files):
        if name != COMPLETE_MARKER:
            (directory / name).write_bytes(files[name])
    with open(directory / COMPLETE_MARKER, "wb") as fh:
        fh.write(files[COMPLETE_MARKER])
        fh.flush()
        os.fsync(fh.fileno())


def commit(root: Path, spec: RunSpec, payload: Mapping[str, Any]) -> Path:
    """Writes a computed run atomically as ``root/<key>`` (temp dir, then rename)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / spec.key
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_name(spec.key), dir=root))
    try:
        _write_files(tmp, spec, payload)
        try:
            os.rename(tmp, final)
        except OSError:
            if not is_complete(final):  # a stale, incomplete directory of that name
                shutil.rmtree(final, ignore_errors=True)
                os.rename(tmp, final)
            # else another writer finished the same run first: keep theirs
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(root: Path) -> list[Path]:
    """Removes temporary directories left by interrupted sweeps; returns what it removed.

    A ``.tmp-<key>-<host>-<pid>-*`` directory of this host is stale once its process is
    gone; one of another host once older than a day. Incomplete run directories (no
    ``meta.json``, e.g. written by hand or by an older tool) are removed too.
    """
    root = Path(root)
    removed = []
    if not root.is_dir():
        return removed
    host = socket.gethostname()
    now = time.time()
    for p in root.iterdir():
        if not p.is_dir():
            continue
        if p.name.startswith(_TMP_PREFIX):
            parts = p.name[len(_TMP_PREFIX) :].split("-")
            stale = True
            if len(parts) >= 3:
                p_host, p_pid = "-".join(parts[1:-2]), parts[-2]
                if p_host == host and p_pid.isdigit():
                    stale = int(p_pid) != os.getpid() and not _pid_alive(int(p_pid))
                else:
                    stale = now - p.stat().st_mtime > _STALE_SECONDS
            if stale:
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
        elif (
            not is_complete(p)
            and len(p.name) == 12
            and all(c in "0123456789abcdef" for c in p.name)
        ):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


# --- reading ------------------------------------------------------------------------------
def load_table(specs: Sequence[RunSpec], root: str | Path | None = None) -> pd.DataFrame:
    """The tidy per-episode table of finished runs, config columns first.

    Raises:
        SweepError: a run that is not in the store.
    """
    frames = []
    for spec in specs:
        d = run_dir(spec, root)
        if not is_complete(d):
            raise SweepError(
                f"run {spec.label} [{spec.key}] is not in {d.parent}; run the sweep first"
            )
        ep = pd.read_parquet(d / "episodes.parquet")
        for name, value in reversed(list(spec.columns.items())):
            ep.insert(0, name, [value] * len(ep))
        frames.append(ep)
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)


def run_info(specs: Sequence[RunSpec], root: str | Path | None = None) -> pd.DataFrame:
    """One row per run: its config columns and ``run.json`` (wall time, iterations, host)."""
    rows = []
    seen = set()
    for spec in specs:
        if spec.key in seen:
            continue
        seen.add(spec.key)
        d = run_dir(spec, root)
        info = json.loads((d / "run.json").read_text()) if (d / "run.json").is_file() else {}
        rows.append({**spec.columns, **{k: v for k, v in info.items() if k != "key"}})
    return pd.DataFrame(rows)


def committed_since(t_unix: float, root: str | Path | None = None) -> list[dict[str, Any]]:
    """``run.json`` of every run this store committed at or after ``t_unix`` (the runs a
    pipeline run computed, whatever their settings)."""
    root = _root(root)
    out = []
    if not root.is_dir():
        return out
    for d in sorted(root.iterdir()):
        f = d / "run.json"
        if not (is_complete(d) and f.is_file()):
            continue
        try:
            info = json.loads(f.read_text())
        except json.JSONDecodeError:
            continue
        if float(info.get("committed_unix", -1.0)) >= t_unix:
            out.append(info)
    return out


def load_state(spec: RunSpec, root: str | Path | None = None) -> dict:
    """The final agent state of a finished run (numpy arrays or a torch state dict)."""
    d = run_dir(spec, root)
    path = d / ("state.pt" if spec.kind == "dqn" else "state.npz")
    if not path.is_file():
        raise SweepError(f"run {spec.label} [{spec.key}] has no saved state in {d}")
    return _load_state(path)


def load_policy(spec: RunSpec, root: str | Path | None = None):
    """The greedy policy of a finished run (a :class:`replication.rollout.Policy`)."""
    state = load_state(spec, root)
    if spec.kind == "dqn":
        policy = GreedyDQN(spec.agent, state)
    else:
        policy = GreedyQTable(spec.agent, state["q"])
    policy.name = f"{policy.name} seed {spec.seed}"
    return policy


def read_all(
    root: str | Path | None = None,
    episodes: int | None = None,
    iterations: int | None = None,
    seeds: Sequence[int] | None = None,
) -> list[RunSpec]:
    """Specs of every complete run of this code version in the store, optionally only
    those of given settings. Runs of another code version (or an unreadable
    ``spec.json``) are skipped: their keys are not this checkout's.

    Args:
        root: the runs directory (default ``results/runs``).
        episodes: keep runs of this many episodes.
        iterations: keep runs with this iteration cap (``max_iterations``).
        seeds: keep runs of these seeds.
    """
    root = _root(root)
    out = []
    if not root.is_dir():
        return out
    for d in sorted(root.iterdir()):
        if not (d.is_dir() and is_complete(d) and (d / "spec.json").is_file()):
            continue
        stored = json.loads((d / "spec.json").read_text())
        if stored.get("config", {}).get("code") != CODE_VERSION:
            continue
        try:
            spec = RunSpec.from_dict(stored["spec"])
        except (KeyError, TypeError, ReplicationError):
            continue
        if spec.key != d.name:
            continue
        if episodes is not None and spec.episodes != episodes:
            continue
        if seeds is not None and spec.seed not in set(seeds):
            continue
        if iterations is not None and spec.scenario.max_iterations != iterations:
            continue
        out.append(spec)
    return out
