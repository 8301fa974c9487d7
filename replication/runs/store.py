"""The run store: one directory per run key, verified on every read, written atomically.

Each finished run is a directory ``results/runs/<key>/`` holding ``spec.json``,
``run.json`` (timing, host), ``episodes.parquet``, ``state.npz`` or ``state.pt`` and
``meta.json``. ``meta.json`` is written last and records each other file's SHA-256 and
size, the key, and a digest of itself. The run is written into a temporary sibling (a
:func:`replication.files.temp_name`) and renamed into place, so a run directory is either
complete or absent.

A cached run is used only if it passes :func:`problem`: every file is a regular file
(never a symlink, a FIFO or a device) of the size ``meta.json`` records, checked before it
is read, and matches its checksum; ``meta.json`` is unedited and the recorded spec is the
spec asked for. One that fails, or whose state or table cannot be loaded, is moved aside
into ``runs/.replication-quarantine/`` (never deleted), named in one :class:`CacheWarning`
line, and recomputed by the sweep. :func:`clean_stale` removes only the project's own
temporary names. While a process computes a run it holds an advisory lock on
``runs/.replication-locks/<key>`` (:func:`lock`; :mod:`replication.runs.claims`), so two
pipelines on one results directory share the work. Only the process that called the
sweep writes here (workers return bytes), so a Dask cluster needs no shared filesystem.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from replication import files, paths
from replication.agents import GreedyDQN, GreedyQTable
from replication.runs.code_version import CODE_VERSION
from replication.runs.spec import RunSpec, canonical_json
from replication.train import load_state as _load_state
from replication.validation import ReplicationError, SweepError

#: A run directory is complete once this file exists (written last).
COMPLETE_MARKER = "meta.json"
#: Version of the ``meta.json`` layout (2: file checksums and a self-digest).
STORE_FORMAT = 2
#: Where runs that failed their check are moved (inside the runs directory).
QUARANTINE = ".replication-quarantine"
#: Where the per-key lock files live (inside the runs directory).
LOCKS = ".replication-locks"
#: The largest ``meta.json`` or ``spec.json`` read, bytes (a few kB in practice).
SMALL_FILE = 1 << 20


class CacheWarning(UserWarning):
    """A cached run failed its check: it was moved aside (and is recomputed by a sweep)."""


def is_complete(run_dir: Path) -> bool:
    """True once a run directory holds its completion marker (meta.json); see
    :func:`problem` for whether its contents can be trusted."""
    return (Path(run_dir) / COMPLETE_MARKER).is_file()


def _root(root: str | Path | None) -> Path:
    return Path(root) if root is not None else paths.runs(create=False)


def run_dir(spec: RunSpec, root: str | Path | None = None) -> Path:
    """The directory of a run (whether or not it exists yet)."""
    return _root(root) / spec.key


def state_file(spec: RunSpec) -> str:
    """The name of a run's saved agent state."""
    return "state.pt" if spec.kind == "dqn" else "state.npz"


def _checksum(data: bytes) -> dict[str, Any]:
    return {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}


def _self_digest(meta: Mapping[str, Any]) -> str:
    body = {k: v for k, v in meta.items() if k != "digest"}
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()


def _plain(obj: Any) -> Any:
    """What ``obj`` reads back as from JSON (tuples become lists...)."""
    return json.loads(json.dumps(obj))


# --- writing ------------------------------------------------------------------------------
def _spec_json(spec: RunSpec) -> bytes:
    record = {"spec": spec.to_dict(), "config": spec.config, "key": spec.key}
    return json.dumps(record, indent=2, sort_keys=True).encode()


def _meta_json(spec: RunSpec, trained: bytes, contents: Mapping[str, bytes]) -> bytes:
    """The training loop's meta.json plus the key, the files' checksums and a self-digest."""
    meta = json.loads(trained) if trained else {}
    meta.update(
        key=spec.key,
        store_format=STORE_FORMAT,
        files={name: _checksum(data) for name, data in sorted(contents.items())},
    )
    meta["digest"] = _self_digest(meta)
    return json.dumps(meta, indent=2, sort_keys=True).encode()


def _write(path: Path, data: bytes) -> None:
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _write_files(directory: Path, spec: RunSpec, payload: Mapping[str, Any]) -> None:
    """spec.json, run.json and the data files (each flushed to disk), then meta.json."""
    contents = {
        "spec.json": _spec_json(spec),
        "run.json": json.dumps(payload["info"], indent=2, sort_keys=True).encode(),
    }
    produced = payload["files"]
    for name in sorted(produced):
        if name != COMPLETE_MARKER:
            contents[name] = produced[name]
    for name, data in contents.items():
        _write(directory / name, data)
    _write(directory / COMPLETE_MARKER, _meta_json(spec, produced.get(COMPLETE_MARKER), contents))


def commit(root: Path, spec: RunSpec, payload: Mapping[str, Any]) -> Path:
    """Writes a computed run atomically as ``root/<key>`` (a locked temporary directory,
    then a rename).

    If a directory of that name is already there, a verified copy of the run (another
    writer finished first) is kept; anything else is quarantined, not deleted.

    Raises:
        OSError: naming the run directory (a full disk...); nothing is left behind.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / spec.key
    tmp = files.Temporary(final, directory=True)
    try:
        try:
            _write_files(tmp.tmp, spec, payload)
        except OSError as err:
            if err.errno is None:
                raise
            why = f"{err.strerror} (writing run {spec.label})"
            raise OSError(err.errno, why, str(final)) from err
        try:
            tmp.commit()
        except OSError:
            if not final.exists():
                raise
            why = problem(final, spec)
            if why is not None:  # not this run: moved aside, then ours takes the name
                quarantine(final, spec, why, "replaced by the run just computed")
                tmp.commit()
            # else another writer finished the same run first: keep theirs
        files.fsync(root)
    finally:
        tmp.discard()  # a no-op once committed
    return final


def clean_stale(root: Path) -> list[Path]:
    """Removes the temporary run directories of interrupted sweeps; returns them.

    Only the project's own temporary names (:func:`replication.files.temp_name`) whose
    process is gone are removed; any other directory or file is left alone.
    """
    return files.clean_stale(root)


# --- checking -----------------------------------------------------------------------------
def _unreadable(name: str, err: OSError) -> str:
    if isinstance(err, FileNotFoundError):
        return f"{name} is missing"
    return f"{name} is unreadable ({err.strerror or type(err).__name__})"


def _integrity(d: Path) -> tuple[dict | None, str | None]:
    """``(meta, None)`` if every file of ``d`` matches meta.json, else ``(None, why)``.

    Each file is checked to be a regular file of the recorded size before it is read.
    """
    try:
        meta = json.loads(files.read_regular(d / COMPLETE_MARKER, limit=SMALL_FILE))
    except FileNotFoundError:
        return None, "no meta.json"
    except OSError as err:
        return None, _unreadable(COMPLETE_MARKER, err)
    except ValueError as err:
        return None, f"meta.json is unreadable ({type(err).__name__})"
    if not isinstance(meta, dict) or not isinstance(meta.get("files"), dict):
        return None, "meta.json lists no checksums"
    if meta.get("digest") != _self_digest(meta):
        return None, "meta.json does not match its digest (edited)"
    for name, want in sorted(meta["files"].items()):
        size = want.get("size") if isinstance(want, dict) else None
        if not isinstance(size, int) or size < 0 or "/" in name:
            return None, f"meta.json records no size for {name!r}"
        try:
            data = files.read_regular(d / name, size=size)
        except OSError as err:
            return None, _unreadable(name, err)
        if _checksum(data) != want:
            return None, f"{name} does not match its checksum ({len(data)} bytes)"
    return meta, None


def problem(d: str | Path, spec: RunSpec) -> str | None:
    """Why the directory ``d`` is not a verified copy of ``spec``'s run, or None.

    Checks that meta.json is unedited and names this key; that it lists exactly this
    run's files and each matches its SHA-256 and size; and that ``spec.json`` records
    this run: its key, its resolved config, and a spec that resolves to that config.
    """
    d = Path(d)
    meta, why = _integrity(d)
    if why is not None:
        return why
    if meta.get("key") != spec.key:
        return f"meta.json is run {meta.get('key')!r}'s"
    wanted = {"spec.json", "run.json", "episodes.parquet", state_file(spec)}
    if set(meta["files"]) != wanted:
        return f"meta.json lists {sorted(meta['files'])}, not {sorted(wanted)}"
    try:
        stored = json.loads(files.read_regular(d / "spec.json", limit=SMALL_FILE))
        recorded = RunSpec.from_dict(stored["spec"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError, ReplicationError) as err:
        return f"spec.json does not hold a spec ({type(err).__name__})"
    # The resolved run must be the one asked for (its labels may differ: two specs that
    # resolve to one config are one run, e.g. a scenario named or rebuilt by overrides).
    if not (
        stored.get("key") == spec.key
        and stored.get("config") == _plain(spec.config)
        and recorded.config == spec.config
    ):
        return "spec.json records another run than the one asked for"
    return None


def _warn(message: str) -> None:
    """One warning line (no source line under it)."""
    warnings.warn_explicit(message, CacheWarning, "replication.runs.store", 0)


def quarantine(d: Path, spec: RunSpec | None, why: str, then: str) -> Path | None:
    """Moves a run directory that failed its check into :data:`QUARANTINE`; one warning.

    Returns the new place, or None if it could not be moved (then the warning says so).
    """
    d = Path(d)
    label = f"run {spec.label} [{d.name}]" if spec is not None else f"run directory {d.name}"
    dest = d.parent / QUARANTINE / f"{d.name}.{time.time_ns()}"
    try:
        dest.parent.mkdir(exist_ok=True)
        os.rename(d, dest)
    except OSError as err:
        _warn(f"{label} failed its check ({why}) and could not be moved aside ({err.strerror})")
        return None
    _warn(f"{label} failed its check ({why}); moved to {dest}; {then}")
    return dest


def verified(root: str | Path, spec: RunSpec, then: str = "it is recomputed") -> bool:
    """True if the store holds a verified copy of ``spec``'s run; a copy that fails the
    check is quarantined (one warning naming the key) and False is returned."""
    d = run_dir(spec, root)
    if not d.exists():
        return False
    why = problem(d, spec)
    if why is None:
        return True
    quarantine(d, spec, why, then)
    return False


def _checked_dir(spec: RunSpec, root: str | Path | None) -> Path:
    """The run's directory, verified; else SweepError (after quarantining a bad copy)."""
    d = run_dir(spec, root)
    if not d.exists():
        raise SweepError(f"run {spec.label} [{spec.key}] is not in {d.parent}; run the sweep first")
    if not verified(root if root is not None else d.parent, spec, "run the sweep again"):
        raise SweepError(
            f"run {spec.label} [{spec.key}] failed its check (see the warning); "
            "run the sweep again to recompute it"
        )
    return d


# --- sharing the work between processes ---------------------------------------------------
def lock(root: str | Path, key: str) -> files.FileLock:
    """The advisory lock of one run key (held while the run is computed)."""
    return files.FileLock(Path(root) / LOCKS / key)


# --- reading ------------------------------------------------------------------------------
def load_table(specs: Sequence[RunSpec], root: str | Path | None = None) -> pd.DataFrame:
    """The tidy per-episode table of finished runs, config columns first.

    Raises:
        SweepError: a run that is not in the store.
    """
    frames = []
    for spec in specs:
        ep = _loaded(spec, root, "episodes.parquet", lambda p: pd.read_parquet(_bytes(p)))
        n = len(ep)
        config = pd.DataFrame({k: [v] * n for k, v in spec.columns.items()}, index=ep.index)
        frames.append(pd.concat([config, ep], axis=1))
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
        info = json.loads(_bytes(_checked_dir(spec, root) / "run.json").getvalue())
        rows.append({**spec.columns, **{k: v for k, v in info.items() if k != "key"}})
    return pd.DataFrame(rows)


def _bytes(path: Path) -> io.BytesIO:
    """A verified run's file, read as a regular file (it may not have become a FIFO)."""
    return io.BytesIO(files.read_regular(path, limit=1 << 34))


def _loaded(spec: RunSpec, root, name: str, load):
    """``load(path)`` of one of a verified run's files; a file that passes its checksum
    but cannot be loaded (written by someone else's tool) quarantines the run."""
    d = _checked_dir(spec, root)
    try:
        return load(d / name)
    except Exception as err:  # noqa: BLE001 - any failure to load: the run is not usable
        why = f"{name} cannot be loaded ({type(err).__name__}: {str(err)[:200]})"
        quarantine(d, spec, why, "run the sweep again to recompute it")
        raise SweepError(f"run {spec.label} [{spec.key}]: {why}; it was moved aside") from err


def _run_record(d: Path) -> dict[str, Any] | None:
    """A committed run directory's ``run.json``, if it is the one its meta.json records."""
    try:
        meta = json.loads(files.read_regular(d / COMPLETE_MARKER, limit=SMALL_FILE))
        want = meta["files"]["run.json"]
        data = files.read_regular(d / "run.json", size=int(want["size"]))
        ok = meta.get("digest") == _self_digest(meta) and _checksum(data) == want
        info = json.loads(data) if ok else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return info if isinstance(info, dict) else None


def committed_since(
    t_unix: float,
    root: str | Path | None = None,
    code: str | None = None,
    pipeline: str | None = None,
) -> list[dict[str, Any]]:
    """``run.json`` of every run this store committed at or after ``t_unix``: the runs a
    pipeline run computed (``pipeline``: only those its id recorded; ``code``: only those
    of this code version). A ``run.json`` that meta.json does not vouch for, or that is
    not a record of numbers, is skipped."""
    root = _root(root)
    out = []
    if not root.is_dir():
        return out
    for d in sorted(root.iterdir()):
        if len(d.name) != 12 or not is_complete(d):
            continue
        info = _run_record(d)
        if info is None:
            continue
        try:
            when = float(info.get("committed_unix", -1.0))
            steps = int(info.get("physics_steps", 0))
        except (TypeError, ValueError):
            continue
        if when < t_unix or steps < 0:
            continue
        if code is not None and info.get("code") != code:
            continue
        if pipeline is not None and info.get("pipeline") != pipeline:
            continue
        out.append(info)
    return out


def load_state(spec: RunSpec, root: str | Path | None = None) -> dict:
    """The final agent state of a finished run (numpy arrays or a torch state dict).

    Raises:
        SweepError: the run is not stored, failed its check, or its state cannot be
            loaded (then it is quarantined).
    """
    return _loaded(spec, root, state_file(spec), _load_state)


def load_policy(spec: RunSpec, root: str | Path | None = None):
    """The greedy policy of a finished run (a :class:`replication.rollout.Policy`): the
    trained network, or the trained Q table with the policy table it trained with (its
    ties kept as in training, not the first arg-max of Q)."""
    state = load_state(spec, root)
    if spec.kind == "dqn":
        policy = GreedyDQN(spec.agent, state)
    else:
        policy = GreedyQTable(spec.agent, state["q"], state["pi"])
    policy.name = f"{policy.name} seed {spec.seed}"
    return policy


def read_all(
    root: str | Path | None = None,
    episodes: int | None = None,
    iterations: int | None = None,
    seeds: Sequence[int] | None = None,
) -> list[RunSpec]:
    """Specs of every verified run of this code version in the store, optionally only
    those of given settings. Runs of another code version are skipped (their keys are
    not this checkout's); a run of this store format that fails its check (a garbage
    ``spec.json``, a file that does not match its checksum) is quarantined and skipped.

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
        if not (d.is_dir() and is_complete(d)) or files.parse_temp(d.name) is not None:
            continue
        try:
            meta = json.loads(files.read_regular(d / COMPLETE_MARKER, limit=SMALL_FILE))
            if not isinstance(meta, dict) or "store_format" not in meta:
                continue  # an older store's run: no key of this code points at it
            stored = json.loads(files.read_regular(d / "spec.json", limit=SMALL_FILE))
            if stored.get("config", {}).get("code") != CODE_VERSION:
                continue
            spec = RunSpec.from_dict(stored["spec"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError, ReplicationError):
            spec = None
        if spec is None or spec.key != d.name:
            why = _integrity(d)[1] or "spec.json does not rebuild this run"
            quarantine(d, None, why, "it is recomputed by the sweep that needs it")
            continue
        if not verified(root, spec, "it is recomputed by the sweep that needs it"):
            continue
        if episodes is not None and spec.episodes != episodes:
            continue
        if seeds is not None and spec.seed not in set(seeds):
            continue
        if iterations is not None and spec.scenario.max_iterations != iterations:
            continue
        out.append(spec)
    return out
