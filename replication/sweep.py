"""Sweeps of training runs: keyed, cached, resumable, run on local cores or a Dask cluster.

A *run* is one call of :func:`replication.train.train`: an agent kind and its fields, a
scenario and its overrides, a number of episodes and a seed (:class:`RunSpec`). Its *key*
is a short hash of the canonical JSON of the run's fully resolved configuration (every
agent field and every scenario field, defaults included), so changing any parameter, or a
default in the code, changes exactly the keys it affects and only those runs are redone.

Each finished run is a directory ``results/runs/<key>/`` holding ``spec.json``,
``run.json`` (timing, host), ``episodes.parquet``, ``state.npz`` or ``state.pt`` and
``meta.json``, written last. It is written into a temporary sibling
``.tmp-<key>-<host>-<pid>-*`` and renamed into place, so a run directory is either
complete or absent; an interrupted sweep leaves at most temporary directories, which the
next sweep removes. Workers compute and return the files' bytes; only the process that
called :func:`run_sweep` writes, so a Dask cluster needs no shared filesystem.

>>> specs = grid("qlearning", scenario="learnable", seeds=[0, 1], episodes=1500,
...              vary={"alpha": [0.7, 0.8]}, gamma=0.999)
>>> table = run_sweep(specs)          # the tidy per-episode table, config columns included

Executors: ``local`` runs on a ``ProcessPoolExecutor`` (``spawn`` context) with one
worker per core, or in-process when there is a single run or a single worker; ``dask``
submits to ``dask.distributed.Client(address)``, the address from ``DASK_SCHEDULER``
(e.g. ``tcp://10.0.0.5:8786``) unless given. With ``DASK_SCHEDULER`` set, the default
executor is ``dask``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication import paths, scenarios
from replication.agents import AGENTS, ConfigError, make_config
from replication.scenarios import ScenarioError
from replication.train import COLUMNS
from replication.validation import SweepError

#: The per-episode columns of a run's table (defined by the training loop); config
#: columns that would collide with them are prefixed ``agent_``.
EPISODE_COLUMNS = COLUMNS
#: Bumped when the meaning of a stored run changes without any config field changing.
FORMAT_VERSION = 1
#: The modules whose source decides what a run computes (physics, task, learners, loop).
_CODE_MODULES = ("model.py", "scenarios.py", "env.py", "agents.py", "train.py")


def _code_version() -> str:
    """SHA-256 (16 hex digits) of the source of :data:`_CODE_MODULES`: any edit to the
    simulation or the learners changes every key, so no stale run is ever reused."""
    h = hashlib.sha256()
    for name in _CODE_MODULES:
        h.update((Path(__file__).parent / name).read_bytes())
    return h.hexdigest()[:16]


CODE_VERSION = _code_version()
#: Environment variable naming a Dask scheduler (``tcp://host:port``).
DASK_ENV = "DASK_SCHEDULER"
#: Environment variable the pipeline sets to the running notebook's name (progress lines).
LABEL_ENV = "REPLICATION_NOTEBOOK"
#: Environment variable with the default number of local worker processes.
WORKERS_ENV = "REPLICATION_WORKERS"
#: A run directory is complete once this file exists (``TrainResult.save`` writes it last).
COMPLETE_MARKER = "meta.json"
_TMP_PREFIX = ".tmp-"
#: Temporary directories of other hosts are removed once older than this, s.
_STALE_SECONDS = 24 * 3600.0
#: Serialises training inside one process: torch's global generator seeds the initial
#: weights, so two DQN runs in threads of one Dask worker would race for it.
_TRAIN_LOCK = threading.Lock()


# ======================================================================================
# Run specifications
# ======================================================================================
def _jsonable(value: Any) -> Any:
    """Tuples to lists, numpy scalars to Python, recursively (for canonical JSON)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _frozen(value: Any) -> Any:
    """Lists to tuples, config objects to their fields, recursively (hashable values)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _frozen(v)) for k, v in value.items()))
    if isinstance(value, np.generic):
        return value.item()
    return value


def _thawed(pairs: tuple) -> dict:
    out = {}
    for k, v in pairs:
        if (
            isinstance(v, tuple)
            and v
            and all(isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) for p in v)
        ):
            out[k] = _thawed(v)
        else:
            out[k] = v
    return out


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace: the same config always gives the same string."""
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)


@dataclass(frozen=True)
class RunSpec:
    """One training run. Build with :meth:`make` (or :func:`grid`)."""

    kind: str
    """Agent kind: ``qlearning`` or ``dqn``."""
    agent: tuple[tuple[str, Any], ...] = ()
    """Agent config fields given explicitly, as sorted (name, value) pairs."""
    scenario: str = "learnable"
    """Registered scenario name."""
    overrides: tuple[tuple[str, Any], ...] = ()
    """Scenario fields overridden, as sorted (name, value) pairs (e.g. max_iterations)."""
    episodes: int = 1500
    """Training episodes (paper: 1500)."""
    seed: int = 0
    """The run's only seed."""

    @classmethod
    def make(
        cls,
        kind: str,
        scenario: str = "learnable",
        episodes: int = 1500,
        seed: int = 0,
        overrides: Mapping[str, Any] | None = None,
        **agent: Any,
    ) -> RunSpec:
        """A spec from plain arguments; agent fields by name (``alpha=0.7``)."""
        return cls(
            kind=kind,
            agent=tuple(sorted((k, _frozen(v)) for k, v in agent.items())),
            scenario=scenario,
            overrides=tuple(sorted((k, _frozen(v)) for k, v in (overrides or {}).items())),
            episodes=episodes,
            seed=seed,
        )

    @property
    def agent_fields(self) -> dict[str, Any]:
        """The explicit agent fields as a dict."""
        return _thawed(self.agent)

    @property
    def override_fields(self) -> dict[str, Any]:
        """The scenario overrides as a dict."""
        return dict(self.overrides)

    def agent_config(self):
        """The resolved agent config (raises :class:`SweepError` naming a bad field)."""
        try:
            return make_config(self.kind, **self.agent_fields)
        except (ConfigError, TypeError) as err:
            raise SweepError(f"run {self.label}: {err}") from None

    def scenario_config(self) -> scenarios.Scenario:
        """The resolved scenario (raises :class:`SweepError` naming a bad field)."""
        try:
            return scenarios.get(self.scenario, **self.override_fields)
        except ScenarioError as err:
            raise SweepError(f"run {self.label}: {err}") from None

    def validate(self) -> None:
        """Checks every part of the spec without simulating anything."""
        if self.kind not in AGENTS:
            raise SweepError(
                f"run {self.label}: unknown agent kind {self.kind!r}; allowed: {', '.join(AGENTS)}"
            )
        _check_int("episodes", self.episodes, 1, where=f"run {self.label}: ")
        _check_int("seed", self.seed, 0, where=f"run {self.label}: ")
        self.agent_config()
        self.scenario_config()

    def config(self) -> dict:
        """The fully resolved configuration the key hashes (JSON-safe)."""
        sc = self.scenario_config().to_dict()
        sc.pop("name", None)
        sc.pop("description", None)
        return {
            "format": FORMAT_VERSION,
            "code": CODE_VERSION,
            "kind": self.kind,
            "agent": _jsonable(dataclasses.asdict(self.agent_config())),
            "scenario": _jsonable(sc),
            "episodes": int(self.episodes),
            "seed": int(self.seed),
        }

    @property
    def key(self) -> str:
        """12 hex digits of the SHA-256 of :meth:`config`'s canonical JSON."""
        return hashlib.sha256(canonical_json(self.config()).encode()).hexdigest()[:12]

    @property
    def label(self) -> str:
        """A short human-readable description."""
        fields = " ".join(f"{k}={_short(v)}" for k, v in self.agent)
        over = ",".join(f"{k}={_short(v)}" for k, v in self.overrides)
        sc = self.scenario + (f"[{over}]" if over else "")
        return f"{self.kind} {fields} {sc} ep={self.episodes} seed={self.seed}".replace("  ", " ")

    def to_dict(self) -> dict:
        """Plain-data form (what workers receive and ``spec.json`` stores)."""
        return {
            "kind": self.kind,
            "agent": _jsonable(self.agent_fields),
            "scenario": self.scenario,
            "overrides": _jsonable(self.override_fields),
            "episodes": int(self.episodes),
            "seed": int(self.seed),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict`."""
        return cls.make(
            d["kind"],
            d["scenario"],
            d["episodes"],
            d["seed"],
            d.get("overrides") or {},
            **d.get("agent", {}),
        )

    def columns(self) -> dict[str, Any]:
        """Config columns of this run for the tidy table."""
        cfg = self.agent_config()
        sc = self.scenario_config()
        cols: dict[str, Any] = {
            "key": self.key,
            "kind": self.kind,
            "scenario": self.scenario,
            "overrides": ",".join(
                f"{k}={_short(v)}" for k, v in self.overrides if k != "max_iterations"
            ),
            "max_iterations": sc.max_iterations,
            "seed": int(self.seed),
            "alpha": float(cfg.alpha),
            "gamma": float(cfg.gamma),
            "hidden": "x".join(map(str, cfg.hidden)) if self.kind == "dqn" else "",
            "update_rule": getattr(cfg, "update_rule", ""),
            "target_rule": getattr(cfg, "target_rule", ""),
        }
        for k, v in self.agent:
            if k in EPISODE_COLUMNS:  # e.g. the DQN's ``loss`` field vs the episode's loss
                k = f"agent_{k}"
            if k not in cols:
                cols[k] = (
                    v if isinstance(v, (int, float, str, bool)) or v is None else canonical_json(v)
                )
        return cols


def _short(v: Any) -> str:
    if isinstance(v, tuple):
        return (
            "x".join(map(_short, v))
            if all(isinstance(x, (int, float)) for x in v)
            else canonical_json(v)
        )
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _check_int(name: str, value: Any, lo: int, where: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise SweepError(f"{where}parameter {name!r} is {value!r}; allowed: an integer >= {lo}")


def grid(
    kind: str,
    *,
    scenario: str = "learnable",
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    vary: Mapping[str, Sequence[Any]] | None = None,
    **fields: Any,
) -> list[RunSpec]:
    """The runs of a product grid: every combination of ``vary`` values, times every seed.

    Args:
        kind: ``qlearning`` or ``dqn``.
        scenario: a registered scenario name.
        seeds: one run per seed (at least one).
        episodes: training episodes per run.
        iterations: the iteration cap (the scenario override ``max_iterations``); None
            keeps the scenario's own (2000).
        overrides: further scenario fields by name.
        vary: agent fields to sweep, name -> list of values (e.g. ``{"alpha": [0.7, 0.8]}``).
        **fields: fixed agent fields (e.g. ``gamma=0.999, hidden=(20, 20)``).

    Returns:
        The validated specs, seeds innermost.

    Raises:
        SweepError: an empty seed list or ``vary`` list, or any bad field, before
            anything runs.
    """
    seeds = list(seeds)
    if not seeds:
        raise SweepError("parameter 'seeds' is empty; allowed: a non-empty list of integers >= 0")
    over = dict(overrides or {})
    if iterations is not None:
        _check_int("iterations", iterations, 1)
        over["max_iterations"] = int(iterations)
    vary = dict(vary or {})
    for name, values in vary.items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable) or not list(values):
            raise SweepError(f"parameter {name!r} to vary is {values!r}; allowed: a non-empty list")
    names = list(vary)
    specs = []
    for combo in itertools.product(*(list(vary[n]) for n in names)):
        for seed in seeds:
            specs.append(
                RunSpec.make(
                    kind,
                    scenario,
                    episodes,
                    seed,
                    over,
                    **fields,
                    **dict(zip(names, combo, strict=True)),
                )
            )
    validate(specs)
    return specs


def validate(specs: Sequence[RunSpec]) -> None:
    """Checks every spec (kind, agent fields, scenario and overrides, episodes, seed).

    Raises:
        SweepError: the first bad spec, naming the run and the field.
    """
    specs = list(specs)
    if not specs:
        raise SweepError("the sweep has no runs (is a parameter list such as 'seeds' empty?)")
    for s in specs:
        if not isinstance(s, RunSpec):
            raise SweepError(f"not a RunSpec: {s!r}")
        s.validate()


# ======================================================================================
# Notebook parameters
# ======================================================================================
def _is_list(v: Any) -> bool:
    return isinstance(v, (list, tuple))


def _num(v: Any) -> bool:
    return (
        isinstance(v, (int, float, np.integer, np.floating))
        and not isinstance(v, bool)
        and math.isfinite(v)
    )


def _fail(name: str, value: Any, allowed: str) -> None:
    raise SweepError(f"parameter {name!r} is {value!r}; allowed: {allowed}")


def _check_one(name: str, value: Any) -> None:
    base = name.rsplit("_", 1)[-1] if "_" in name else name
    if name == "scenario" or base == "scenario":
        if value not in scenarios.names():
            _fail(name, value, ", ".join(scenarios.names()))
    elif base == "scenarios":  # an empty list means every registered scenario
        if not _is_list(value):
            _fail(name, value, f"a list of {', '.join(scenarios.names())} (empty: all)")
        for v in value:
            if v not in scenarios.names():
                _fail(name, value, f"names among {', '.join(scenarios.names())} (bad: {v!r})")
    elif base == "seeds":
        if not _is_list(value) or not value:
            _fail(name, value, "a non-empty list of integers >= 0")
        if any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0 for s in value):
            _fail(name, value, "a non-empty list of integers >= 0")
        if len(set(value)) != len(value):
            _fail(name, value, "distinct seeds")
    elif base in ("episodes", "iterations", "width", "height"):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            _fail(name, value, "an integer >= 1")
    elif base in ("average", "every", "count"):  # moving_average, camera_every, ..._count
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            _fail(name, value, "an integer >= 0 (0: off)")
    elif base in ("dqn", "ablations"):  # include_dqn, with_ablations
        if not isinstance(value, bool):
            _fail(name, value, "True or False")
    elif base in ("alpha", "alphas"):
        vals = value if base == "alphas" else [value]
        if base == "alphas" and (not _is_list(value) or not value):
            _fail(name, value, "a non-empty list of numbers in (0, 1]")
        for v in vals:
            if not (_num(v) and 0.0 < v <= 1.0):
                _fail(
                    name, value, "numbers in (0, 1]" if base == "alphas" else "a number in (0, 1]"
                )
    elif base in ("gamma", "gammas"):
        vals = value if base == "gammas" else [value]
        if base == "gammas" and (not _is_list(value) or not value):
            _fail(name, value, "a non-empty list of numbers in [0, 1]")
        for v in vals:
            if not (_num(v) and 0.0 <= v <= 1.0):
                _fail(name, value, "a number in [0, 1]")
    elif base == "hidden":
        if (
            not _is_list(value)
            or not value
            or any(
                isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1 for h in value
            )
        ):
            _fail(name, value, "a non-empty list of positive integer layer widths")
    elif base == "executor":
        if value not in ("", "local", "dask"):
            _fail(name, value, "'', 'local' or 'dask'")
    else:
        raise SweepError(f"no check is defined for parameter {name!r}")


def check_parameters(**params: Any) -> dict[str, Any]:
    """Validates notebook parameters by name; returns them unchanged.

    The rule is chosen by the name's last ``_``-separated word: ``scenario``,
    ``scenarios``, ``seeds`` (non-empty, distinct, >= 0), ``episodes``/``iterations``
    (>= 1), ``alpha``/``alphas`` (in (0, 1]), ``gamma``/``gammas`` (in [0, 1]),
    ``hidden`` (positive widths), ``average``/``every``/``count`` (>= 0, 0 is off),
    ``dqn``/``ablations`` (booleans), ``executor``.

    Raises:
        SweepError: naming the first bad parameter, its value and what is allowed.
    """
    for name, value in params.items():
        _check_one(name, value)
    return params


# ======================================================================================
# Running one run (in a worker) and committing it (in the caller)
# ======================================================================================
def compute(spec: Mapping[str, Any] | RunSpec) -> dict[str, Any]:
    """Trains one run and returns its files' bytes; runs in a worker (picklable).

    Returns:
        ``{"key", "files": {name: bytes}, "info": {...}}``; ``meta.json`` is among the
        files and is written last by :func:`commit`.
    """
    from replication import train as train_mod  # imported in the worker

    spec = spec if isinstance(spec, RunSpec) else RunSpec.from_dict(spec)
    cfg, sc = spec.agent_config(), spec.scenario_config()
    with _TRAIN_LOCK:
        t0 = time.perf_counter()
        result = train_mod.train(cfg, scenario=sc, episodes=int(spec.episodes), seed=int(spec.seed))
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


def is_complete(run_dir: Path) -> bool:
    """True once a run directory holds its completion marker (meta.json)."""
    return (Path(run_dir) / COMPLETE_MARKER).is_file()


def _tmp_name(key: str) -> str:
    return f"{_TMP_PREFIX}{key}-{socket.gethostname()}-{os.getpid()}-"


def _write_files(directory: Path, spec: RunSpec, payload: Mapping[str, Any]) -> None:
    """spec.json, run.json, the data files, then meta.json last."""
    (directory / "spec.json").write_text(
        json.dumps(
            {"spec": spec.to_dict(), "config": spec.config(), "key": spec.key},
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


# ======================================================================================
# Progress
# ======================================================================================
class _Progress:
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
            from tqdm import tqdm

            self.bar = tqdm(
                total=total, initial=cached, desc=self.label.strip() or "sweep", unit="run"
            )

    def update(self, spec: RunSpec, info: Mapping[str, Any]) -> None:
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
        if self.bar is not None:
            self.bar.close()


# ======================================================================================
# The sweep
# ======================================================================================
def _resolve_executor(executor: str | None, address: str | None, client) -> str:
    if client is not None:
        return "dask"
    if executor is None or executor == "":
        return "dask" if (address or os.environ.get(DASK_ENV)) else "local"
    if executor not in ("local", "dask"):
        raise SweepError(f"parameter 'executor' is {executor!r}; allowed: 'local' or 'dask'")
    return executor


def _workers(workers: int | None) -> int:
    """``workers``, else ``$REPLICATION_WORKERS``, else one per core."""
    if workers:
        return int(workers)
    env = os.environ.get(WORKERS_ENV, "").strip()
    return int(env) if env.isdigit() and int(env) > 0 else (os.cpu_count() or 1)


def _run_local(
    todo: list[RunSpec], workers: int | None, handle: Callable
) -> list[tuple[RunSpec, BaseException]]:
    failures: list[tuple[RunSpec, BaseException]] = []
    n = max(1, min(_workers(workers), len(todo)))
    if n == 1:
        for spec in todo:
            try:
                payload = compute(spec)
            except Exception as err:  # noqa: BLE001 - collected and re-raised below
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


def _run_dask(
    todo: list[RunSpec], address: str | None, client, workers: int | None, handle: Callable
) -> list[tuple[RunSpec, BaseException]]:
    from dask.distributed import Client, LocalCluster, as_completed

    failures: list[tuple[RunSpec, BaseException]] = []
    with contextlib.ExitStack() as stack:
        if client is None:
            address = address or os.environ.get(DASK_ENV)
            if address:
                client = stack.enter_context(Client(address))
            else:  # no scheduler named: a local cluster, one single-threaded worker per core
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=_workers(workers),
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


def run_sweep(
    specs: Sequence[RunSpec],
    executor: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    label: str | None = None,
    address: str | None = None,
    client=None,
    root: str | Path | None = None,
    on_result: Callable[[RunSpec, Path], None] | None = None,
) -> pd.DataFrame:
    """Runs every spec not yet in the cache and returns the tidy per-episode table.

    Args:
        specs: the runs (see :func:`grid`); all are validated before anything runs.
        executor: ``local`` or ``dask``; default ``dask`` if ``DASK_SCHEDULER`` (or
            ``address``) is set, else ``local``.
        workers: local processes (default ``$REPLICATION_WORKERS``, else one per core);
            for ``dask`` without a scheduler, the size of the local cluster started.
        progress: print a line per finished run (a bar on a terminal).
        label: prefix of the progress lines (default: ``$REPLICATION_NOTEBOOK``).
        address: Dask scheduler address (default ``$DASK_SCHEDULER``).
        client: an existing ``dask.distributed.Client`` (implies ``dask``).
        root: the runs directory (default ``results/runs``).
        on_result: called as ``on_result(spec, run_dir)`` after each run is committed.

    Returns:
        One row per (run, episode): the columns of :data:`replication.train.COLUMNS`
        and the config columns of :meth:`RunSpec.columns`. ``attrs["sweep"]`` holds
        ``computed`` and ``cached`` keys, ``wall_time_s`` of this call and the summed
        ``iterations``.

    Raises:
        SweepError: a bad spec (before anything runs), or runs that failed (after the
            others were committed).
    """
    specs = list(specs)
    validate(specs)
    kind = _resolve_executor(executor, address, client)
    root = Path(root) if root is not None else paths.runs()
    root.mkdir(parents=True, exist_ok=True)
    clean_stale(root)
    label = os.environ.get(LABEL_ENV, "") if label is None else label

    unique: dict[str, RunSpec] = {}
    for s in specs:
        unique.setdefault(s.key, s)
    cached = [k for k in unique if is_complete(root / k)]
    todo = [s for k, s in unique.items() if k not in set(cached)]
    if kind == "local":
        n = max(1, min(_workers(workers), len(todo) or 1))
        where = f" on {n} local process{'es' if n > 1 else ''}" if todo else ""
    else:
        where = f" on dask ({address or os.environ.get(DASK_ENV) or ('client' if client else 'local cluster')})"
    bar = _Progress(label, len(unique), len(cached), progress, where if todo else "")

    computed: list[str] = []

    def handle(spec: RunSpec, payload: Mapping[str, Any]) -> None:
        run_dir = commit(root, spec, payload)
        computed.append(spec.key)
        bar.update(spec, payload["info"])
        if on_result is not None:
            on_result(spec, run_dir)

    t0 = time.perf_counter()
    try:
        if todo:
            if kind == "local":
                failures = _run_local(todo, workers, handle)
            else:
                failures = _run_dask(todo, address, client, workers, handle)
        else:
            failures = []
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    if failures:
        lines = "\n".join(f"  {s.label} [{s.key}]: {type(e).__name__}: {e}" for s, e in failures)
        raise SweepError(
            f"{len(failures)} of {len(todo)} runs failed (the others are saved):\n{lines}"
        )

    table = load_table(specs, root=root)
    table.attrs["sweep"] = {
        "computed": computed,
        "cached": cached,
        "wall_time_s": wall,
        "iterations": int(table["length"].sum()) if len(table) else 0,
        "executor": kind,
    }
    return table


# ======================================================================================
# Reading results
# ======================================================================================
def run_dir(spec: RunSpec, root: str | Path | None = None) -> Path:
    """The directory of a run (whether or not it exists yet)."""
    return (Path(root) if root is not None else paths.runs(create=False)) / spec.key


def load_table(specs: Sequence[RunSpec], root: str | Path | None = None) -> pd.DataFrame:
    """The tidy per-episode table of finished runs, config columns first.

    Raises:
        SweepError: a run that is not in the cache.
    """
    frames = []
    for spec in specs:
        d = run_dir(spec, root)
        if not is_complete(d):
            raise SweepError(
                f"run {spec.label} [{spec.key}] is not in {d.parent}; run the sweep first"
            )
        ep = pd.read_parquet(d / "episodes.parquet")
        cols = spec.columns()
        for name, value in reversed(list(cols.items())):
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
        rows.append({**spec.columns(), **{k: v for k, v in info.items() if k != "key"}})
    return pd.DataFrame(rows)


def load_state(spec: RunSpec, root: str | Path | None = None) -> dict:
    """The final agent state of a finished run (numpy arrays or a torch state dict)."""
    from replication.train import load_state as _load

    d = run_dir(spec, root)
    path = d / ("state.pt" if spec.kind == "dqn" else "state.npz")
    if not path.is_file():
        raise SweepError(f"run {spec.label} [{spec.key}] has no saved state in {d}")
    return _load(path)


def load_policy(spec: RunSpec, root: str | Path | None = None):
    """The greedy policy of a finished run (a :class:`replication.rollout.Policy`)."""
    from replication.agents import GreedyDQN, GreedyQTable

    cfg = spec.agent_config()
    state = load_state(spec, root)
    policy = GreedyDQN(cfg, state) if spec.kind == "dqn" else GreedyQTable(cfg, state["q"])
    policy.name = f"{policy.name} seed {spec.seed}"
    return policy


def read_all(
    root: str | Path | None = None,
    episodes: int | None = None,
    iterations: int | None = None,
    seeds: Sequence[int] | None = None,
) -> list[RunSpec]:
    """Specs of every complete run in the cache, optionally only those of given settings.

    Args:
        root: the runs directory (default ``results/runs``).
        episodes: keep runs of this many episodes.
        iterations: keep runs with this iteration cap (``max_iterations``).
        seeds: keep runs of these seeds.
    """
    root = Path(root) if root is not None else paths.runs(create=False)
    out = []
    if not root.is_dir():
        return out
    for d in sorted(root.iterdir()):
        if not (d.is_dir() and is_complete(d) and (d / "spec.json").is_file()):
            continue
        stored = json.loads((d / "spec.json").read_text())
        spec = RunSpec.from_dict(stored["spec"])
        if episodes is not None and spec.episodes != episodes:
            continue
        if seeds is not None and spec.seed not in set(seeds):
            continue
        if iterations is not None and stored["config"]["scenario"]["max_iterations"] != iterations:
            continue
        out.append(spec)
    return out
