"""What a sweep shows while it runs, and where an interactive notebook writes.

One progress report per sweep (:class:`Progress`), in one of three styles:

* ``bar``: a tqdm text bar on stderr with the time left, redrawn in place (``\\r``
  frames): in a terminal;
* ``lines``: a plain line per computed run, ``[label] k/N done: <run> (s; time left)``, and
  no ``\\r`` frames: when stderr is a file or a pipe (a log stays readable);
* ``widget``: tqdm's notebook widget, in a Jupyter kernel started by hand.

Under ``make replicate`` the notebooks' output is relayed by the pipeline, so the kernel
cannot see the pipeline's stderr: the pipeline sets :data:`PROGRESS_ENV` to ``bar`` or
``lines`` for its kernels, from whether its own stderr is a terminal
(:func:`style_for`).

A notebook run interactively (in a Jupyter kernel, not by the pipeline or papermill)
writes to :data:`SCRATCH_RESULTS` unless ``REPLICATION_RESULTS`` is set, and says where
(:func:`use_scratch_results`); a sweep it starts that would train for longer than
:data:`WARN_AFTER_S` prints an estimate first (:func:`long_run_warning`).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm as tqdm_std
from tqdm.auto import tqdm as tqdm_auto

from replication import paths
from replication.runs.spec import RunSpec

#: Environment variable the pipeline sets to the running notebook's name (progress lines).
LABEL_ENV = "REPLICATION_NOTEBOOK"
#: Environment variable the pipeline sets for its kernels: ``bar`` or ``lines``.
PROGRESS_ENV = "REPLICATION_PROGRESS"
STYLES = ("bar", "lines", "widget")
#: Where a notebook run interactively writes, unless ``REPLICATION_RESULTS`` is set.
SCRATCH_RESULTS = paths.REPO_ROOT / "build" / "scratch-results"
#: Cost of one training iteration in one worker, s, for the interactive estimate: the
#: committed report's sweep (``results/REPORT.md``, provenance) averaged about 10 µs per
#: iteration per process over its Q-learning and DQN runs. An estimate, not a measurement.
SECONDS_PER_ITERATION = 1e-5
#: An interactive sweep estimated to take longer than this, s, warns before it starts.
WARN_AFTER_S = 180.0
#: tqdm's bar with the time left spelled out.
BAR_FORMAT = "{l_bar}{bar}| {n_fmt}/{total_fmt} runs [{elapsed} elapsed, {remaining} left{postfix}]"

_papermill = False  # set by note_papermill(): this kernel runs papermill's parameters


def style_for(stream=None) -> str:
    """``bar`` if ``stream`` (default ``sys.stderr``) is a terminal, else ``lines``."""
    stream = sys.stderr if stream is None else stream
    try:
        return "bar" if stream.isatty() else "lines"
    except (AttributeError, ValueError):  # closed or not a file
        return "lines"


def in_kernel() -> bool:
    """True inside a Jupyter (IPython ZMQ) kernel."""
    if "IPython" not in sys.modules:
        return False
    shell = sys.modules["IPython"].get_ipython()
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


def note_papermill() -> None:
    """Marks this kernel as papermill's (its injected parameters were seen): not interactive."""
    global _papermill
    _papermill = True


def interactive() -> bool:
    """True in a Jupyter kernel that neither the pipeline nor papermill started."""
    return in_kernel() and not os.environ.get(LABEL_ENV) and not _papermill


def use_scratch_results() -> Path:
    """Points ``REPLICATION_RESULTS`` at :data:`SCRATCH_RESULTS` unless it is set; prints
    where this session's results go and returns it."""
    if os.environ.get(paths.RESULTS_ENV) is None:
        os.environ[paths.RESULTS_ENV] = str(SCRATCH_RESULTS)
        why = f"a scratch directory; set {paths.RESULTS_ENV} to write elsewhere"
    else:
        why = f"${paths.RESULTS_ENV}"
    root = paths.results()
    print(f"interactive run: results go to {root} ({why})", flush=True)
    return root


def estimate_s(specs: Sequence[RunSpec], workers: int) -> float:
    """An upper estimate of the wall time of training ``specs`` on ``workers`` processes:
    runs x episodes x the iteration cap x :data:`SECONDS_PER_ITERATION`."""
    iterations = sum(s.episodes * s.scenario.max_iterations for s in specs)
    return iterations * SECONDS_PER_ITERATION / max(1, min(workers, len(specs) or 1))


def long_run_warning(specs: Sequence[RunSpec], workers: int) -> str | None:
    """The warning for a sweep estimated to take longer than :data:`WARN_AFTER_S`, or None."""
    seconds = estimate_s(specs, workers)
    if seconds <= WARN_AFTER_S:
        return None
    episodes = sorted({s.episodes for s in specs})
    caps = sorted({s.scenario.max_iterations for s in specs})
    return (
        f"WARNING: this sweep trains {len(specs)} runs x {'/'.join(map(str, episodes))} "
        f"episodes x up to {'/'.join(map(str, caps))} iterations: up to about "
        f"{_duration(seconds)} on {min(workers, len(specs))} worker(s), at "
        f"{SECONDS_PER_ITERATION * 1e6:g} µs per iteration. Interrupt the kernel and lower "
        "seeds, episodes or iterations in the parameters cell for a quicker try."
    )


def _duration(seconds: float) -> str:
    if seconds < 3600:
        return f"{math.ceil(seconds / 60)} min"
    return f"{seconds / 3600:.1f} h"


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def default_style() -> str:
    """The style of a sweep started here: :data:`PROGRESS_ENV` if set (the pipeline's
    kernels), a widget in a Jupyter kernel, else by whether stderr is a terminal."""
    given = os.environ.get(PROGRESS_ENV, "")
    if given in STYLES:
        return given
    return "widget" if in_kernel() else style_for()


class Progress:
    """One progress report per sweep: runs done of the total, training iterations per
    second and the time left, in a ``style`` of :data:`STYLES` (default
    :func:`default_style`); nothing when disabled. One line before it says how many runs
    there are, how many are cached and where the others go.
    """

    def __init__(
        self,
        label: str,
        total: int,
        cached: int,
        enabled: bool,
        where: str,
        style: str | None = None,
    ):
        self.style = default_style() if style is None else style
        self.label = f"[{label}] " if label else ""
        self.total, self.cached, self.done = total, cached, cached
        self.enabled = enabled
        self.iterations = 0
        self.t0 = time.perf_counter()
        self.bar = None
        if not enabled:
            return
        todo = total - cached
        print(
            f"{self.label}sweep: {total} runs, {cached} cached, {todo} to compute{where}",
            flush=True,
        )
        if todo and self.style != "lines":
            self.bar = (tqdm_auto if self.style == "widget" else tqdm_std)(
                total=total,
                initial=cached,
                desc=self.label.strip() or "sweep",
                unit="run",
                file=sys.stderr,
                mininterval=1.0,
                bar_format=BAR_FORMAT if self.style == "bar" else None,
                ncols=None if self.style == "widget" else _columns(),
            )

    def update(self, spec: RunSpec, info: Mapping[str, Any]) -> None:
        """One more run finished."""
        self.done += 1
        self.iterations += int(info.get("iterations", 0))
        elapsed = max(time.perf_counter() - self.t0, 1e-9)
        rate = self.iterations / elapsed
        if self.bar is not None:
            self.bar.set_postfix_str(f"{rate:,.0f} it/s", refresh=False)
            self.bar.update(1)
        elif self.enabled and self.style == "lines":
            left = elapsed / (self.done - self.cached) * (self.total - self.done)
            print(
                f"{self.label}{self.done}/{self.total} done: {spec.label} "
                f"({float(info.get('wall_time_s', 0.0)):.1f} s; {rate:,.0f} it/s; "
                f"about {_clock(left)} left)",
                flush=True,
            )

    def close(self) -> None:
        """Closes the bar, if any."""
        if self.bar is not None:
            self.bar.close()


def _columns() -> int:
    """The bar's width: ``$COLUMNS`` (the pipeline passes its terminal's), else this
    process's terminal's, else 100."""
    return max(40, shutil.get_terminal_size((100, 24)).columns)
