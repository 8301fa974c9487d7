"""Where a notebook's wall time went, measured: the pipeline's per-notebook breakdown.

Each part is measured on its own, and the parts are not forced to add up:

* ``kernel_start_s``: from the pipeline handing the notebook to papermill (conversion,
  the parameter check, the kernel's launch) to its first cell's start;
* ``sweeps``: each sweep's record (:mod:`replication.runs.timing`): its wall time, the
  compute in it and the compute's tail (waiting on the last batch);
* ``figures_s``, ``recordings_s``, ``other_cells_s``: the cells' own times (papermill's
  per-cell durations) less the sweeps that ran in them, by what the cell calls
  (``recording.``/``video.``: recordings; ``figures.``: figures; else other);
* ``finish_s``: from the last cell's end to papermill's return (the last save, the
  kernel's shutdown).

``accounted_s`` is their sum and ``wall_s`` the notebook's wall time measured around it;
``gap`` is the share of the wall time the parts leave out (between cells, papermill's
saves).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from replication.runs import executors, timing

#: What a cell's source calls, and the part of the breakdown its time goes to.
KINDS = (("recordings_s", ("recording.", "video.")), ("figures_s", ("figures.",)))


def _unix(stamp: str | None) -> float | None:
    """papermill's ISO time stamp as Unix seconds (None if absent)."""
    if not stamp:
        return None
    t = dt.datetime.fromisoformat(stamp)
    return (t if t.tzinfo else t.replace(tzinfo=dt.UTC)).timestamp()


def cells(executed: str | Path | None) -> list[dict[str, Any]]:
    """Each executed cell's ``start``, ``end`` (Unix s) and part (``figures_s``, ...)."""
    if executed is None or not Path(executed).is_file():
        return []
    nb = json.loads(Path(executed).read_text())
    out = []
    for c in nb.get("cells", []):
        pm = c.get("metadata", {}).get("papermill", {})
        start, end = _unix(pm.get("start_time")), _unix(pm.get("end_time"))
        if start is None or end is None:
            continue
        src = "".join(c.get("source", "")) if c.get("cell_type") == "code" else ""
        part = next((k for k, calls in KINDS if any(x in src for x in calls)), "other_cells_s")
        out.append({"start": start, "end": end, "part": part})
    return out


def notebook(
    executed: str | Path | None,
    started_unix: float,
    ended_unix: float,
    sweeps: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """The breakdown of one notebook's run (see the module's docstring).

    Args:
        executed: the executed ``.ipynb`` (its cells' times), or None.
        started_unix: when the pipeline handed it to papermill.
        ended_unix: when papermill returned.
        sweeps: the records of the sweeps its kernel ran (:func:`timing.read`).
    """
    run = cells(executed)
    parts = {"figures_s": 0.0, "recordings_s": 0.0, "other_cells_s": 0.0}
    for c in run:
        inside = sum(
            s["wall_s"]
            for s in sweeps
            if c["start"] <= s["started_unix"] + s["wall_s"] / 2 <= c["end"]
        )
        parts[c["part"]] += max(0.0, c["end"] - c["start"] - inside)
    # Without the cells' times, neither the kernel's start nor the finish is known.
    first = run[0]["start"] if run else started_unix
    last = run[-1]["end"] if run else ended_unix
    sweep_rows = [
        {k: s.get(k) for k in ("wall_s", "compute_s", "tail_s", "executor", "workers", "computed")}
        for s in sweeps
    ]
    out: dict[str, Any] = {
        "wall_s": ended_unix - started_unix,
        "kernel_start_s": max(0.0, first - started_unix),
        "sweeps": sweep_rows,
        "sweeps_s": sum(s["wall_s"] for s in sweeps),
        "tail_s": sum(s["tail_s"] for s in sweeps),
        **parts,
        "finish_s": max(0.0, ended_unix - last),
        "executor": _executor(sweeps),
    }
    keys = ("kernel_start_s", "sweeps_s", *parts, "finish_s")
    out["accounted_s"] = sum(out[k] for k in keys)
    out["gap"] = 1 - out["accounted_s"] / out["wall_s"] if out["wall_s"] > 0 else 0.0
    return out


def _executor(sweeps: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The executor the notebook's sweeps used (the default one if none computed)."""
    used = [s for s in sweeps if s.get("computed")]
    if used:
        return {"kind": used[-1]["executor"], "workers": max(int(s["workers"]) for s in used)}
    return executor()


def executor() -> dict[str, Any]:
    """The executor this pipeline's sweeps default to: ``dask`` (its scheduler) when
    ``DASK_SCHEDULER`` is set, else ``local`` and its number of worker processes."""
    address = os.environ.get(executors.DASK_ENV, "").strip()
    if address:
        return {"kind": "dask", "scheduler": address}
    return {"kind": "local", "workers": executors.workers(None)}


def measure(name: str, executed, started_unix: float, ended_unix: float, pipeline: str) -> dict:
    """The breakdown of notebook ``name`` in pipeline run ``pipeline``, from its sweeps'
    records."""
    return notebook(executed, started_unix, ended_unix, timing.read(pipeline, name))


def discard(pipeline: str) -> None:
    """Removes one pipeline run's sweep records (once its breakdown is written)."""
    shutil.rmtree(timing.records_dir(pipeline), ignore_errors=True)
