"""``make replicate``: run every notebook, in order, into ``results/``.

    python -m replication.pipeline                 # the paper's settings, 5 seeds
    python -m replication.pipeline --quick         # the same pipeline, small (minutes)
    python -m replication.pipeline --seeds 0 1 2 --scenario paper --only 02_qlearning

Each notebook ``notebooks/NN_name.py`` (jupytext py:percent) is converted to a temporary
``.ipynb`` and executed by papermill with the parameters ``scenario``, ``seeds``,
``episodes`` and ``iterations``; the executed copy goes to ``results/notebooks/``. The
notebooks' sweeps share the run cache (``results/runs``), so a rerun only computes what
changed. Timings go to ``results/pipeline.json``, with where each notebook's wall time
went (:mod:`replication.outputs.breakdown`); the report notebook reads them.

Everything is checked before the first notebook starts: the settings, the results
directory (writable; ``REPLICATION_RESULTS`` and ``REPLICATION_CACHE`` made absolute once,
here, for every kernel), ``REPLICATION_WORKERS`` and the Dask scheduler (contacted once,
with a short timeout); a parameter a notebook does not declare is refused before its
kernel starts. The executed copy is written under a temporary name and renamed when done.

One results directory holds one pipeline's outputs at a time (:class:`ResultsLock`): a
second pipeline of the same settings and code shares the work, one of other settings or
another code version is refused with a message naming the first (or waits: ``--wait``).
The physics floor counts this pipeline's runs only (each records the pipeline's id).

The kernel runs in its own process group, which the pipeline kills whenever a notebook
ends, however it ends (error, Ctrl-C, SIGTERM); if the pipeline itself is killed, the
kernel notices its parent is gone and exits, and its pool workers die with it. The
pipeline in turn ends with whatever started it, ``make`` included
(:func:`replication.lifetime.end_with_parent`): killed, or signalled alone.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import secrets
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from replication import files, lifetime, parameters, paths, speed
from replication.outputs import breakdown, provenance, report
from replication.outputs.results_lock import ResultsLock, identity
from replication.paper import settings as paper
from replication.runs import executors
from replication.runs.progress import PROGRESS_ENV, style_for
from replication.runs.sweep import LABEL_ENV, PIPELINE_ENV
from replication.validation import ParameterError, unknown
from replication.world import jit

#: The notebooks, in the order they run.
NOTEBOOKS: tuple[str, ...] = (
    "01_robot_model",
    "02_qlearning",
    "03_dqn",
    "04_controllers",
    "05_scenarios",
    "06_authors_world",
    "08_inference",  # before the report, which reads its posterior
    "07_report",
)
#: The notebook that writes REPORT.md (its floor line is finished once the pipeline ends).
REPORT_NOTEBOOK = "07_report"
#: The paper's settings (Section IV: 1500 episodes of at most 2000 iterations), 5 seeds.
PAPER_SETTINGS: dict[str, Any] = {
    "scenario": "gazebo",
    "seeds": [0, 1, 2, 3, 4],
    "episodes": paper.EPISODES,
    "iterations": paper.ITERATIONS,
}
#: ``--quick``: the same pipeline in a few minutes (3 seeds, so verdicts can be computed).
QUICK_SETTINGS: dict[str, Any] = {
    "scenario": "gazebo",
    "seeds": [0, 1, 2],
    "episodes": 100,
    "iterations": 300,
}
#: The kernel the notebooks name (installed into the venv by the Makefile).
KERNEL = "replication"
#: Process groups of the kernels this process started (killed when their notebook ends).
_KERNEL_GROUPS: set[int] = set()


def kernel_name() -> str:
    """``replication`` if that kernel is installed, else ``python3`` (this interpreter)."""
    try:  # optional: without jupyter_client, the native kernel
        from jupyter_client.kernelspec import KernelSpecManager

        if KERNEL in KernelSpecManager().find_kernel_specs():
            return KERNEL
    except Exception:  # noqa: BLE001 - any failure: fall back to the native kernel
        pass
    return "python3"


def kernel_manager_class():
    """nbclient's kernel manager, noting each kernel's process group when it starts.

    It provisions CurveZMQ keys for kernels that declare support (ipykernel's kernelspecs
    do), jupyter_client's ``transport_encryption="auto"``: the supported way to keep
    IPKernelApp from warning that the kernel runs over TCP without encryption.

    Its shutdown sends no SIGINT: jupyter_client interrupts a kernel before asking it to
    shut down, and the idle kernel, torn down meanwhile, printed ``KeyboardInterrupt caught
    in kernel`` and a ``--- Logging error ---`` traceback at the end of every notebook.
    papermill shuts the kernel down once its cells have ended (a cell that times out is
    interrupted by nbclient first), and the pipeline kills the kernel's group afterwards."""
    from jupyter_client.manager import AsyncKernelManager  # optional: heavy import

    class TrackedKernelManager(AsyncKernelManager):
        def __init__(self, **kwargs):
            kwargs.setdefault("transport_encryption", "auto")
            super().__init__(**kwargs)

        async def _async_interrupt_kernel(self):
            if not self.shutting_down:  # the shutdown's own interrupt is skipped
                await super()._async_interrupt_kernel()

        async def _async_launch_kernel(self, kernel_cmd, **kw):
            await super()._async_launch_kernel(kernel_cmd, **kw)
            prov = self.provisioner
            _KERNEL_GROUPS.add(getattr(prov, "pgid", None) or prov.pid)

    return TrackedKernelManager


def kill_kernels() -> None:
    """Kills the process group of every kernel this process started (the kernel and any
    worker it left), never this process's own group."""
    own = os.getpgid(0)
    while _KERNEL_GROUPS:
        group = _KERNEL_GROUPS.pop()
        try:
            if group == own:
                os.kill(group, signal.SIGKILL)  # not a group leader: only the kernel itself
            else:
                os.killpg(group, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def check_parameters(name: str, notebook: str | Path, given: Mapping[str, Any]) -> None:
    """Refuses parameters the notebook's ``parameters`` cell does not declare.

    Raises:
        ParameterError: naming the unknown parameters and the declared ones.
    """
    import papermill  # optional: heavy import

    declared = list(papermill.inspect_notebook(str(notebook)))
    extra = sorted(set(given) - set(declared))
    if extra:
        unknown(ParameterError, f"parameter(s) of notebook {name}", extra, declared)


def _finish(partial: Path, out: Path) -> None:
    """Writes the executed notebook (papermill's last save) onto ``out`` atomically, its
    recorded output path made ``out``'s."""
    nb = json.loads(partial.read_text())
    nb.get("metadata", {}).get("papermill", {})["output_path"] = str(out)
    files.write_text(out, json.dumps(nb, indent=1, ensure_ascii=False) + "\n")


def execute(
    name: str,
    parameters: Mapping[str, Any],
    output_dir: str | Path | None = None,
    stream: bool = True,
    timeout: int | None = None,
) -> Path:
    """Executes ``notebooks/<name>.py`` with papermill; returns the executed ``.ipynb``.

    Args:
        name: notebook stem, e.g. ``02_qlearning``.
        parameters: injected after the ``parameters`` cell.
        output_dir: default ``results/notebooks``.
        stream: echo the cells' stdout/stderr to this process's (progress lines).
        timeout: per-cell timeout, s (None: no limit).

    Raises:
        ParameterError: a parameter the notebook does not declare (before its kernel
            starts).
        papermill.PapermillExecutionError: a cell failed (the executed copy, with the
            traceback, is still written; its path is the error's ``executed_notebook``).
    """
    import jupytext  # optional: only executing notebooks needs these (heavy imports)
    import papermill

    src = paths.NOTEBOOKS / f"{name}.py"
    if not src.is_file():
        raise FileNotFoundError(f"no notebook {src}; known: {', '.join(NOTEBOOKS)}")
    out_dir = Path(output_dir) if output_dir is not None else paths.executed_notebooks()
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"{name}.ipynb"
    held = files.Temporary(out)  # papermill saves here after every cell; locked meanwhile
    partial = held.tmp
    previous = os.environ.get(LABEL_ENV)
    os.environ[LABEL_ENV] = name
    try:
        with tempfile.TemporaryDirectory(prefix="replication-nb-") as tmp:
            ipynb = Path(tmp) / f"{name}.ipynb"
            jupytext.write(jupytext.read(src), ipynb, fmt="ipynb")
            check_parameters(name, ipynb, parameters)
            try:
                papermill.execute_notebook(
                    str(ipynb),
                    str(partial),
                    parameters=dict(parameters),
                    kernel_name=kernel_name(),
                    cwd=str(paths.NOTEBOOKS),
                    progress_bar=False,
                    log_output=False,
                    stdout_file=sys.stdout if stream else None,
                    stderr_file=sys.stderr if stream else None,
                    execution_timeout=timeout,
                    kernel_manager_class=kernel_manager_class(),
                )
            except papermill.PapermillExecutionError as err:
                if partial.is_file():  # complete: the record of a failed execution
                    _finish(partial, out)
                    err.executed_notebook = out
                raise
            _finish(partial, out)
    finally:
        kill_kernels()
        held.discard()
        if previous is None:
            os.environ.pop(LABEL_ENV, None)
        else:
            os.environ[LABEL_ENV] = previous
    return out


def _write_log(log: dict[str, Any]) -> None:
    files.write_text(paths.pipeline_log(), json.dumps(log, indent=2, sort_keys=True))


#: The results tree's folders the pipeline writes (stale temporaries are removed from them).
_OUTPUT_DIRS = ("", "figures", "data", "recordings", "notebooks")


def check(settings: Mapping[str, Any], only: Sequence[str] | None = None) -> list[str]:
    """Everything the pipeline can check before it starts a notebook; returns the
    notebooks to run.

    Raises:
        ParameterError: a bad setting or an unknown notebook.
        SettingError: a bad ``REPLICATION_WORKERS`` or an unreachable ``DASK_SCHEDULER``.
        StorageError: a results directory that cannot be written.
    """
    parameters.check(
        scenario=settings["scenario"],
        seeds=list(settings["seeds"]),
        episodes=settings["episodes"],
        iterations=settings["iterations"],
    )
    names = list(only) if only else list(NOTEBOOKS)
    bad = [n for n in names if n not in NOTEBOOKS]
    if bad:
        unknown(ParameterError, "notebook(s)", bad, NOTEBOOKS)
    executors.workers(None)
    executors.check_scheduler()
    files.ensure_writable(paths.results(), "results")
    return names


def pin_paths() -> Path:
    """Makes ``$REPLICATION_RESULTS`` (and ``$REPLICATION_CACHE``, if set) absolute in this
    process's environment, so the kernels, which run in ``notebooks/``, write and read the
    trees this process named; returns the results root.

    Raises:
        SettingError: either is set but empty.
    """
    root = paths.pin_results()
    if jit.CACHE_ENV in os.environ:
        os.environ[jit.CACHE_ENV] = str(jit.cache_root())
    return root


@contextlib.contextmanager
def _environment(values: Mapping[str, str]) -> Iterator[None]:
    """Sets environment variables for the kernels this process starts, then restores them."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run(
    settings: Mapping[str, Any],
    only: Sequence[str] | None = None,
    stream: bool = True,
    wait: bool = False,
) -> dict[str, Any]:
    """Runs the notebooks in order; returns the timing log (also ``results/pipeline.json``).

    Raises:
        BusyError: another pipeline, of other settings or code, writes the results
            directory (waited for if ``wait``; see :class:`ResultsLock`).
    """
    names = check(settings, only)
    token = secrets.token_hex(8)
    pinned = {paths.RESULTS_ENV: str(paths.results()), PIPELINE_ENV: token}
    # The kernels' sweeps draw a bar if this process's stderr is a terminal, else print lines.
    pinned[PROGRESS_ENV] = os.environ.get(PROGRESS_ENV) or style_for(sys.stderr)
    if pinned[PROGRESS_ENV] == "bar":
        pinned["COLUMNS"] = str(shutil.get_terminal_size().columns)
    if jit.CACHE_ENV in os.environ:
        pinned[jit.CACHE_ENV] = str(jit.cache_root())
    with _environment(pinned):
        results = paths.results()
        lock = ResultsLock(results, identity(settings), token)
        lock.acquire(wait)
        try:
            for sub in _OUTPUT_DIRS:
                files.clean_stale(results / sub)
            return _run_notebooks(names, settings, stream, token)
        finally:
            breakdown.discard(token)  # the sweeps' timing records (the log holds them)
            lock.release()


def _run_notebooks(
    names: Sequence[str], settings: Mapping[str, Any], stream: bool, token: str
) -> dict[str, Any]:
    t0 = time.perf_counter()
    log: dict[str, Any] = {
        "settings": dict(settings),
        "notebooks": {},
        "started_unix": time.time(),
        "results": str(paths.results()),
        "pipeline_id": token,
        "executor": breakdown.executor(),
        "breakdown": {},  # per notebook: kernel start, sweeps (and their tails), cells
    }
    # B of the physics floor, measured in this run (and again at the end: the faster counts).
    log["bare_step_us"] = speed.bare_step_us(settings["scenario"])
    _write_log(log)
    for i, name in enumerate(names, 1):
        print(f"\n=== [{i}/{len(names)}] {name} ===", flush=True)
        t, began = time.perf_counter(), time.time()
        out = execute(name, settings, stream=stream)
        log["notebooks"][name] = time.perf_counter() - t
        log["breakdown"][name] = breakdown.measure(name, out, began, time.time(), token)
        log["total_s"] = time.perf_counter() - t0
        _write_log(log)
        print(f"=== [{i}/{len(names)}] {name}: {log['notebooks'][name]:.1f} s ===", flush=True)
    log["bare_step_us"] = min(log["bare_step_us"], speed.bare_step_us(settings["scenario"]))
    log["total_s"] = time.perf_counter() - t0
    log["floor"] = provenance.floor(log, wall_s=log["total_s"])
    _write_log(log)
    if REPORT_NOTEBOOK in names and log["floor"] is not None:
        report.update_floor(log["floor"])  # the report's line, with the final wall time
    return log


def where(results: Path | None = None, report: bool = True) -> str:
    """A short listing of what the pipeline wrote (``report``: REPORT.md was written)."""
    root = results or paths.results()

    def count(sub: str, pattern: str, noun: str = "file") -> str:
        d = root / sub
        found = [p for p in d.glob(pattern) if not files.parse_temp(p.name)] if d.is_dir() else []
        if noun == "run directory":  # complete ones, not what else sits there
            found = [p for p in found if len(p.name) == 12 and (p / "meta.json").is_file()]
            noun = "run director" + ("y" if len(found) == 1 else "ies")
        elif len(found) != 1:
            noun += "s"
        return f"{len(found)} {noun}"

    lines = [f"results:     {root}"]
    if report and (root / "REPORT.md").is_file():
        lines.append(f"report:      {root / 'REPORT.md'}")
    lines += [
        f"figures:     {root / 'figures'}  ({count('figures', '*.png')} as PNG; PDF and data beside)",
        f"recordings:  {root / 'recordings'}  ({count('recordings', '*.rrd')}; `make view RRD=...`)",
        f"notebooks:   {root / 'notebooks'}  ({count('notebooks', '*.ipynb')} executed)",
        f"runs cache:  {root / 'runs'}  ({count('runs', '[0-9a-f]*', 'run directory')})",
    ]
    return "\n".join(lines)


def _parse_seeds(values: Sequence[str]) -> list[int]:
    out = []
    for v in values:
        for part in v.replace(",", " ").split():
            try:
                out.append(int(part))
            except ValueError:
                raise SystemExit(f"--seeds: {part!r} is not an integer") from None
    return out


def _quiet_end() -> None:
    """An interrupted pipeline ends without a traceback: its kernels are killed at once,
    and asyncio's report of the cell left unfinished (nbclient's task) is not printed."""
    logging.getLogger("asyncio").setLevel(logging.CRITICAL + 1)
    kill_kernels()


def _exit_on_signal(signum: int, _frame) -> None:
    """SIGTERM / SIGHUP: leave through ``finally`` (the kernel's group is killed there),
    once: a second signal (the parent-death signal and the watchdog both send one) is
    ignored while the pipeline ends."""
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    _quiet_end()
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``make replicate``)."""
    ap = argparse.ArgumentParser(
        prog="python -m replication.pipeline", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument(
        "--quick", action="store_true", help="small settings: the same pipeline in minutes"
    )
    ap.add_argument("--seeds", nargs="+", default=None, help="seeds, e.g. '0 1 2' or 0,1,2")
    ap.add_argument("--scenario", default=None, help="scenario for the figures and the report")
    ap.add_argument("--episodes", type=int, default=None, help="training episodes per run")
    ap.add_argument("--iterations", type=int, default=None, help="iteration cap per episode")
    ap.add_argument(
        "--only",
        nargs="+",
        default=None,
        choices=NOTEBOOKS,
        metavar="NOTEBOOK",
        help=f"run only these of {', '.join(NOTEBOOKS)}",
    )
    ap.add_argument("--quiet", action="store_true", help="do not echo the notebooks' output")
    ap.add_argument(
        "--wait",
        action="store_true",
        help="wait for a pipeline of other settings or code that writes the results directory",
    )
    args = ap.parse_args(argv)
    settings = dict(QUICK_SETTINGS if args.quick else PAPER_SETTINGS)
    if args.seeds is not None:
        settings["seeds"] = _parse_seeds(args.seeds)
    for k in ("scenario", "episodes", "iterations"):
        if getattr(args, k) is not None:
            settings[k] = getattr(args, k)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _exit_on_signal)
    if argv is None:  # the command line: end with whatever started it (make, killed or
        lifetime.end_with_parent(signal.SIGTERM)  # signalled alone), cleaning up first
    t0 = time.perf_counter()
    try:
        print(f"replicate: {settings} -> {paths.results()}", flush=True)
        log = run(settings, only=args.only, stream=not args.quiet, wait=args.wait)
    except KeyboardInterrupt:
        _quiet_end()
        print(
            f"\nreplicate interrupted after {time.perf_counter() - t0:.0f} s; "
            "the finished runs are kept: run it again to resume",
            file=sys.stderr,
        )
        return 130
    except Exception as err:  # noqa: BLE001 - report where to look, then fail
        print(
            f"\nreplicate FAILED after {time.perf_counter() - t0:.0f} s: {type(err).__name__}: {err}",
            file=sys.stderr,
        )
        executed = getattr(err, "executed_notebook", None)
        if executed is not None:
            print(f"the executed notebook, with its traceback: {executed}", file=sys.stderr)
        return 1
    finally:
        kill_kernels()
    total = time.perf_counter() - t0
    print("\n" + where(report=REPORT_NOTEBOOK in log["notebooks"]))
    print(f"total wall time: {total:.0f} s ({total / 60:.1f} min)")
    if log.get("floor") is not None:
        print(provenance.floor_line(log["floor"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
