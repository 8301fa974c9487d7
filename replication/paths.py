"""Every path the project writes or reads, from one place, relative to the repository root.

The results root is ``results/`` in the repository unless the environment variable
``REPLICATION_RESULTS`` names another directory (tests and scaled-out runs use it); set
but empty, it is refused (it never falls back to the committed ``results/``). A relative
path is taken from the current directory; the pipeline makes it absolute once, at its
start, and hands that to its kernels (which run in ``notebooks/``), so one run writes one
tree. The functions read the variable at call time, so a notebook kernel started with it
set, or a test that sets it, sees its own tree::

    results/
      runs/<key>/          one training run: spec.json, run.json, episodes.parquet,
                           state.npz | state.pt, meta.json (written last)
      figures/             fig*.png, fig*.pdf and the data beside each (csv / parquet)
      data/                tidy tables the figures are drawn from (rollouts, summaries)
      recordings/*.rrd     Rerun recordings of rollouts and learning curves
      videos/*.mp4         greedy rollouts rendered by MuJoCo
      notebooks/*.ipynb    executed copies of notebooks/*.py (outputs, never committed)
      REPORT.md            the replication report
"""

from __future__ import annotations

import os
from pathlib import Path

from replication.validation import SettingError, fail

#: The repository root (the directory holding ``pyproject.toml``).
REPO_ROOT = Path(__file__).resolve().parent.parent
#: Environment variable that relocates the results tree.
RESULTS_ENV = "REPLICATION_RESULTS"

NOTEBOOKS = REPO_ROOT / "notebooks"
ENVIRONMENT_LOCK = REPO_ROOT / "environment.lock"


def results() -> Path:
    """The results root, absolute: ``$REPLICATION_RESULTS`` if set, else ``<repo>/results``.

    Raises:
        SettingError: ``$REPLICATION_RESULTS`` is set but empty.
    """
    value = os.environ.get(RESULTS_ENV)
    if value is None:
        return REPO_ROOT / "results"
    if not value.strip():
        fail(SettingError, RESULTS_ENV, value, "a directory path (unset for <repo>/results)")
    return Path(value).expanduser().resolve()


def pin_results() -> Path:
    """Sets ``$REPLICATION_RESULTS`` to the absolute results root (so processes started
    in another directory write the same tree); returns it."""
    root = results()
    os.environ[RESULTS_ENV] = str(root)
    return root


def _sub(name: str, create: bool) -> Path:
    path = results() / name
    if create:
        path.mkdir(parents=True, exist_ok=True)
    return path


def runs(create: bool = True) -> Path:
    """Cached training runs, one directory per run key."""
    return _sub("runs", create)


def figures(create: bool = True) -> Path:
    """Figures and the data drawn in them."""
    return _sub("figures", create)


def data(create: bool = True) -> Path:
    """Tidy tables (rollouts, summaries) the figures and the report read."""
    return _sub("data", create)


def recordings(create: bool = True) -> Path:
    """Rerun ``.rrd`` recordings."""
    return _sub("recordings", create)


def videos(create: bool = True) -> Path:
    """Videos of greedy rollouts (MP4 or GIF)."""
    return _sub("videos", create)


def executed_notebooks(create: bool = True) -> Path:
    """Executed notebook copies (papermill outputs)."""
    return _sub("notebooks", create)


def report() -> Path:
    """The replication report, ``REPORT.md``."""
    results().mkdir(parents=True, exist_ok=True)
    return results() / "REPORT.md"


def pipeline_log() -> Path:
    """Timings of the last ``make replicate`` (written by :mod:`replication.pipeline`)."""
    results().mkdir(parents=True, exist_ok=True)
    return results() / "pipeline.json"
