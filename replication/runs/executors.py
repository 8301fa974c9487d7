"""Where runs are computed: in this process, on a local process pool, or on Dask.

The runs go to workers in batches (:func:`batches`: DQN runs of one network shape and
recipe together, so their updates are one batched computation; Q-learning runs one by
one). :func:`compute_batch` trains a batch in lockstep and returns each run's files'
bytes; it is what every executor calls, in whatever process, and each run is then
committed on its own. A run's numbers do not depend on its batch. ``local`` runs on a ``ProcessPoolExecutor`` (``spawn``
context) with one worker per core, kept warm from one sweep of a process to the next
(:mod:`replication.runs.pool`), or in-process when there is a single run or a single
worker; ``dask`` submits to ``dask.distributed.Client(address)``, the address from
``DASK_SCHEDULER`` (e.g. ``tcp://10.0.0.5:8786``) unless given, or to a local cluster.
With ``DASK_SCHEDULER`` set, the default executor is ``dask``. Specs cross a process
boundary as plain data (:meth:`RunSpec.to_dict`).

Local pool workers start from the package, never from the user's script: a spawned
worker would otherwise run the ``__main__`` script again (a script without an
``if __name__ == "__main__":`` guard would start its sweep once more in every worker).
Workers never outlive the process that started them: each local pool worker calls
:func:`replication.lifetime.die_with_parent` first (a parent-death signal and a parent-pid
watchdog), so a killed pipeline or notebook kernel leaves no worker computing; they ignore
Ctrl-C (the process that started them handles it and kills them, so an interrupt prints no
traceback per worker). The pool is handed a few batches per worker at a time, each claimed
(its runs locked) just before (:func:`run_local`'s ``start``). A Dask scheduler is
contacted once, up front, with a short timeout (:func:`check_scheduler`; ``tcp://`` or
``tls://``, the latter with Dask's TLS settings present), and ``REPLICATION_WORKERS`` is
checked and capped at the core count (:func:`workers`).
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import ssl
import tempfile
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from replication import train
from replication.runs import pool
from replication.runs.code_version import CODE_VERSION
from replication.runs.spec import RunSpec
from replication.validation import POSITIVE, Choice, SettingError, SweepError, fail

#: Environment variable naming a Dask scheduler (``tcp://host:port``).
DASK_ENV = "DASK_SCHEDULER"
#: Environment variable with the default number of local worker processes.
WORKERS_ENV = "REPLICATION_WORKERS"
EXECUTORS = ("local", "dask")
#: How long a Dask scheduler may take to answer, s (a closed port fails at once).
DASK_TIMEOUT_S = 5.0
#: Serialises training inside one process (threads of one Dask worker): a batch's timing
#: is its own, and torch's thread setting is global.
_TRAIN_LOCK = threading.Lock()

#: What an executor reports back: (spec, error) for each run that failed.
Failures = list[tuple[RunSpec, BaseException]]


#: About this many runs make one batch: a batched update's cost per run hardly falls
#: beyond it (measured: 0.51 ms per network alone, 0.24 in a batch of 5, 0.22 of 15, for
#: one standard-options update of 2 x 40), and smaller batches balance the workers' load.
TARGET_BATCH = 5
#: At most this many runs go to a worker as one batch.
MAX_BATCH = 16
#: Dask's TLS settings a ``tls://`` scheduler needs (its environment variables).
DASK_TLS_ENV = (
    "DASK_DISTRIBUTED__COMM__TLS__CA_FILE",
    "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT",
    "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY",
)


def batches(todo: Sequence[RunSpec], n_workers: int) -> list[list[RunSpec]]:
    """The runs as batches for workers (each batch trained in one process, in lockstep:
    :func:`replication.train.run_batch`).

    DQN runs of one :func:`replication.train.group_key` (a network shape and minibatch
    recipe; alpha, gamma, seeds and scenarios may differ) are split into near-equal
    batches of about :data:`TARGET_BATCH` runs (at most :data:`MAX_BATCH`), their number
    a multiple of the workers', so that their updates are batched and the workers share
    them evenly. Q-learning runs have
    nothing to share: one run per batch, which balances the load best. DQN batches come
    first (the longest), the most updates per episode first; the order of runs inside
    a group is kept. The grouping depends only on the specs and ``n_workers``.
    """
    groups: dict[tuple, list[RunSpec]] = {}
    for spec in todo:
        groups.setdefault(train.group_key(spec.agent), []).append(spec)
    out: list[list[RunSpec]] = []
    for key, specs in groups.items():
        if key[0] != "dqn":
            out += [[s] for s in specs]
            continue
        w = max(1, n_workers)
        n = min(len(specs), w * math.ceil(len(specs) / (w * TARGET_BATCH)))
        n = max(n, math.ceil(len(specs) / MAX_BATCH))
        size, extra = divmod(len(specs), n)
        start = 0
        for i in range(n):
            stop = start + size + (i < extra)
            out.append(specs[start:stop])
            start = stop

    def cost(batch: list[RunSpec]) -> tuple:
        cfg = batch[0].agent
        dqn = cfg.kind == "dqn"
        return (dqn, cfg.updates_per_episode if dqn else 0, len(batch))

    return sorted(out, key=cost, reverse=True)


def compute(spec: Mapping[str, Any] | RunSpec) -> dict[str, Any]:
    """Trains one run and returns its files' bytes (a batch of one: :func:`compute_batch`)."""
    return compute_batch([spec])[0]


def compute_batch(specs: Sequence[Mapping[str, Any] | RunSpec]) -> list[dict[str, Any]]:
    """Trains a batch of runs in this process (in lockstep) and returns, per run, its
    files' bytes; runs in a worker (picklable).

    Returns:
        One ``{"key", "files": {name: bytes}, "info": {...}}`` per spec, in order;
        ``meta.json`` is among the files and is written last by
        :func:`replication.runs.store.commit`. ``info["wall_time_s"]`` is the run's own
        share of the batch's time (its episodes plus its share of the batched updates),
        so the runs' times add up to the batch's; ``info["physics_steps"]`` counts the
        MuJoCo steps the run simulated.
    """
    specs = [s if isinstance(s, RunSpec) else RunSpec.from_dict(s) for s in specs]
    runs = [train.Run(s.agent, s.scenario, s.episodes, s.seed) for s in specs]
    with _TRAIN_LOCK:
        t0 = time.perf_counter()
        results = train.run_batch(runs)
        batch_wall = time.perf_counter() - t0
    out = []
    for spec, result in zip(specs, results, strict=True):
        with tempfile.TemporaryDirectory(prefix="replication-run-") as tmp:
            result.save(tmp)
            files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file()}
        iterations = int(result.table["length"].sum())
        wall = float(result.table["wall_time_s"].iloc[-1]) if len(result.table) else 0.0
        info = {
            "key": spec.key,
            "label": spec.label,
            "wall_time_s": wall,
            "iterations": iterations,
            "iterations_per_s": iterations / wall if wall > 0 else math.nan,
            "physics_steps": int(result.physics_steps),
            "episodes_run": int(len(result.table)),
            "diverged_at": result.diverged_at,
            "batch_size": len(specs),
            "batch_wall_time_s": batch_wall,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "code": CODE_VERSION,  # the worker's: a sweep refuses a run of another checkout
            "finished_unix": time.time(),
        }
        out.append({"key": spec.key, "files": files, "info": info})
    return out


def resolve_executor(executor: str | None, address: str | None, client) -> str:
    """``local`` or ``dask``: ``dask`` with a client, a scheduler address or
    ``$DASK_SCHEDULER``, else ``local`` (unless named)."""
    if client is not None:
        return "dask"
    if executor is None or executor == "":
        return "dask" if (address or os.environ.get(DASK_ENV)) else "local"
    return Choice(EXECUTORS).check("executor", executor, SweepError, "argument")


def workers(n: int | None) -> int:
    """``n``, else ``$REPLICATION_WORKERS``, else one per core; at most one per core.

    Raises:
        SweepError: ``n`` is not an integer >= 1.
        SettingError: ``$REPLICATION_WORKERS`` is set but not an integer >= 1.
    """
    cores = os.cpu_count() or 1
    if n is not None:
        return min(POSITIVE.check("workers", n, SweepError, "argument"), cores)
    env = os.environ.get(WORKERS_ENV, "").strip()
    if not env:
        return cores
    if not (env.isascii() and env.isdigit() and int(env) >= 1):  # not '²', which isdigit
        fail(SettingError, WORKERS_ENV, env, f"an integer >= 1 (capped at the {cores} cores)")
    return min(int(env), cores)


def check_scheduler(address: str | None = None, timeout: float = DASK_TIMEOUT_S) -> str | None:
    """Contacts the Dask scheduler (``address``, else ``$DASK_SCHEDULER``) once, with a
    short timeout; returns the address (None when none is named).

    Only ``tcp://`` and ``tls://`` are accepted. A ``tcp://`` address is tried with a
    plain TCP connection (no Dask import); a ``tls://`` one needs Dask's TLS settings (the
    CA, this client's certificate and key: :data:`DASK_TLS_ENV` or Dask's config) and is
    tried with a TLS handshake using them. An unreachable scheduler, or one that refuses
    the certificate, fails here, in seconds, not 30 s into a sweep.

    Raises:
        SettingError: a malformed address, another transport, missing TLS settings, or a
            scheduler that does not answer.
    """
    named = address if address else os.environ.get(DASK_ENV, "").strip()
    if not named:
        return None
    what = "argument" if address else None
    name = "address" if address else DASK_ENV
    allowed = "a Dask scheduler address tcp://host:port or tls://host:port"
    try:
        url = urllib.parse.urlsplit(named if "://" in named else f"tcp://{named}")
        host, port = url.hostname, url.port
    except ValueError:
        host = port = None
    if not host or port is None or url.scheme not in ("tcp", "tls"):
        fail(SettingError, name, named, allowed, what)
    tls = _tls_context(name, named, what) if url.scheme == "tls" else None
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            if tls is not None:
                with tls.wrap_socket(sock, server_hostname=host) as conn:
                    _accepted(conn)
    except (OSError, ssl.SSLError) as err:
        reason = getattr(err, "reason", None) or err.strerror or type(err).__name__
        fail(
            SettingError,
            name,
            named,
            f"{allowed} that answers within {timeout:g} s ({reason})",
            what,
        )
    return named


def tls_security():
    """Dask's ``Security`` for a ``tls://`` scheduler: the CA, this client's certificate
    and key from :data:`DASK_TLS_ENV` (read now), else from Dask's config; encryption
    required."""
    from dask.distributed import Security  # optional: heavy import

    config = Security()
    ca, cert, key = (
        os.environ.get(env) or getattr(config, attr)
        for env, attr in zip(
            DASK_TLS_ENV, ("tls_ca_file", "tls_client_cert", "tls_client_key"), strict=True
        )
    )
    return Security(
        tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True
    )


def _accepted(conn: ssl.SSLSocket) -> None:
    """Waits briefly for the scheduler's first bytes: with TLS 1.3 a server refuses a
    client's certificate only after the handshake (an alert, or a closed connection)."""
    conn.settimeout(1.0)
    try:
        if conn.recv(1) == b"":
            raise ConnectionResetError(0, "the scheduler closed the connection (our certificate?)")
    except TimeoutError:
        pass  # it waits for us to speak: accepted


def _tls_context(name: str, named: str, what: str | None) -> ssl.SSLContext:
    """A client TLS context from the settings ``Client`` will use (:func:`tls_security`)."""
    sec = tls_security()
    found = (sec.tls_ca_file, sec.tls_client_cert, sec.tls_client_key)
    missing = [env for env, v in zip(DASK_TLS_ENV, found, strict=True) if not v]
    if missing:
        need = f"a tls:// scheduler with Dask's TLS settings (missing: {', '.join(missing)})"
        fail(SettingError, name, named, need, what)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False  # as Dask: the certificates, signed by the CA, identify
    try:
        ctx.load_verify_locations(sec.tls_ca_file)
        ctx.load_cert_chain(sec.tls_client_cert, sec.tls_client_key)
    except (OSError, ssl.SSLError) as err:
        why = getattr(err, "strerror", None) or str(err)
        fail(SettingError, name, named, f"a tls:// scheduler with readable TLS files ({why})", what)
    return ctx


def describe(kind: str, n_todo: int, n_workers: int | None, address: str | None, client) -> str:
    """Where the runs go, for the progress line (empty when nothing is to compute)."""
    if not n_todo:
        return ""
    if kind == "local":
        n = max(1, min(workers(n_workers), n_todo))
        return f" on {n} local process{'es' if n > 1 else ''}"
    target = address or os.environ.get(DASK_ENV) or ("client" if client else "local cluster")
    return f" on dask ({target})"


def _handle_batch(batch: list[RunSpec], payloads, handle: Callable, n_workers: int) -> None:
    """Hands each run of a finished batch to ``handle``, its info noting the executor's
    number of workers (the parallelism the pipeline's physics floor divides by)."""
    for spec, payload in zip(batch, payloads, strict=True):
        handle(spec, {**payload, "info": {**payload["info"], "workers": n_workers}})


def _as_is(batch: Sequence[RunSpec]) -> Sequence[RunSpec]:
    """What ``start`` does to a batch when no sweep claims it: nothing."""
    return batch


def run_local(
    todo: list[RunSpec],
    n_workers: int | None,
    handle: Callable,
    start: Callable[[Sequence[RunSpec]], Sequence[RunSpec]] = _as_is,
) -> Failures:
    """Computes ``todo`` in this process or on a local pool (:mod:`replication.runs.pool`),
    in :func:`batches`; ``start(batch)`` is called just before a batch is computed (it
    returns the runs to compute of it: the sweep claims them there), and
    ``handle(spec, payload)`` in this process for each run as its batch finishes (each
    run is committed on its own)."""
    failures: Failures = []
    capacity = workers(n_workers)
    n = max(1, min(capacity, len(todo)))
    work = batches(todo, n)

    def done(batch, payloads, err) -> None:
        if err is not None:
            failures.extend((spec, err) for spec in batch)
        else:
            _handle_batch(list(batch), payloads, handle, capacity)

    if n == 1:
        for batch in work:
            batch = list(start(batch))
            if not batch:
                continue
            try:
                payloads = compute_batch(batch)
            except Exception as err:  # noqa: BLE001 - collected and re-raised by the sweep
                done(batch, None, err)
                continue
            done(batch, payloads, None)
        return failures
    pool.run_batches(compute_batch, work, min(n, len(work)), start, done, RunSpec.to_dict)
    return failures


def dask_workers(client) -> int:
    """The number of worker threads of a Dask cluster (at least 1)."""
    info = client.scheduler_info().get("workers", {})
    return max(1, sum(int(w.get("nthreads", 1)) for w in info.values()))


@contextlib.contextmanager
def _dask_client(address: str | None, client, n_workers: int | None):
    """The client to submit to: the one given, one of the scheduler named (with Dask's
    security settings, TLS for ``tls://``), or one of a local cluster started here."""
    from dask.distributed import Client, LocalCluster  # optional: heavy import

    if client is not None:
        yield client
        return
    address = address or os.environ.get(DASK_ENV)
    with contextlib.ExitStack() as stack:
        if address:
            tls = address.startswith("tls://")
            security = tls_security() if tls else None
            client = stack.enter_context(Client(address, timeout=DASK_TIMEOUT_S, security=security))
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
        yield client


def run_dask(
    todo: list[RunSpec],
    address: str | None,
    client,
    n_workers: int | None,
    handle: Callable,
    start: Callable[[Sequence[RunSpec]], Sequence[RunSpec]] = _as_is,
) -> Failures:
    """Computes ``todo`` on Dask (a client, a scheduler address, or a local cluster), in
    the same :func:`batches` as local for the same number of workers, a few batches per
    worker thread in flight (each through ``start`` just before it is submitted)."""
    from dask.distributed import as_completed  # optional: heavy import

    failures: Failures = []
    with _dask_client(address, client, n_workers) as client:
        capacity = dask_workers(client)
        queue = deque(batches(todo, capacity))
        live: dict[str, tuple[Any, list[RunSpec]]] = {}  # future key -> (future, batch)
        running = as_completed([])

        def submit() -> None:
            while queue and len(live) < pool.IN_FLIGHT * capacity:
                batch = list(start(queue.popleft()))
                if batch:
                    key = "replication-batch-" + "-".join(s.key for s in batch)[:200]
                    fut = client.submit(
                        compute_batch, [s.to_dict() for s in batch], key=key, pure=False
                    )
                    live[fut.key] = (fut, batch)
                    running.add(fut)

        try:
            submit()
            for fut in running:
                _, batch = live.pop(fut.key)
                if fut.status == "error":
                    failures += [(spec, fut.exception()) for spec in batch]
                else:
                    _handle_batch(batch, fut.result(), handle, capacity)
                submit()
        except BaseException:
            client.cancel([f for f, _ in live.values()])
            raise
    return failures
