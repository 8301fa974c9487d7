"""Where the wall time goes: each sweep's compute and tail, and each notebook's parts,
measured on their own, adding up to its wall time."""

from __future__ import annotations

import json

import pytest

from replication import paths, pipeline
from replication.outputs import breakdown
from replication.outputs.report import sections
from replication.runs import sweep, timing
from replication.runs.spec import grid


def _clock(events, workers):
    clock = timing.SweepClock()
    clock.workers = workers
    clock.events = [(t, kind, frozenset(keys)) for t, kind, keys in events]
    return clock


def test_the_tail_starts_when_a_worker_goes_idle_with_no_more_work():
    # 2 workers, 4 one-run batches: a, b at t=0; c when a is back (t=2), d when b is (t=3).
    # After d's submission, c and d are out on the 2 workers; c back at t=5 leaves one
    # worker idle with nothing to do: the tail is 5 -> 9 (d back).
    events = [
        (0, "submit", "a"),
        (0, "submit", "b"),
        (2, "done", "a"),
        (2, "submit", "c"),
        (3, "done", "b"),
        (3, "submit", "d"),
        (5, "done", "c"),
        (9, "done", "d"),
    ]
    assert _clock(events, 2).tail() == (9, 4)
    # One worker never idles before the end: no tail.
    assert _clock(events, 1).tail() == (9, 0)
    # A batch of two runs is busy until both are back.
    two = [(0, "submit", "ab"), (0, "submit", "c"), (1, "done", "a"), (4, "done", "c")]
    assert _clock([*two, (6, "done", "b")], 2).tail() == (6, 2)
    # More workers than batches: the tail counts from the first batch back.
    assert _clock([(0, "submit", "a"), (1, "done", "a")], 4).tail() == (1, 0)
    assert _clock([], 2).tail() == (0.0, 0.0)


def _notebook(tmp_path, cells):
    nb = {"cells": [], "metadata": {}}
    for kind, src, start, end in cells:
        stamp = {
            "start_time": f"2026-01-01T00:00:{start:06.3f}+00:00",
            "end_time": f"2026-01-01T00:00:{end:06.3f}+00:00",
        }
        nb["cells"].append({"cell_type": kind, "source": src, "metadata": {"papermill": stamp}})
    p = tmp_path / "nb.ipynb"
    p.write_text(json.dumps(nb))
    return p


def test_a_notebooks_parts_are_its_cells_less_their_sweeps(tmp_path):
    t0 = breakdown._unix("2026-01-01T00:00:00+00:00")
    nb = _notebook(
        tmp_path,
        [
            ("code", "table = sweep.run_sweep(specs)", 2.0, 12.0),
            ("code", "fig = figures.show(fig, 'x')", 12.0, 15.0),
            ("code", "with recording.Recording(p) as rec: ...", 15.0, 20.0),
            ("markdown", "# text", 20.0, 20.5),
        ],
    )
    sweeps = [
        {
            "started_unix": t0 + 3.0,
            "wall_s": 8.0,
            "compute_s": 7.0,
            "tail_s": 2.0,
            "executor": "local",
            "workers": 2,
            "computed": 4,
        }
    ]
    b = breakdown.notebook(nb, t0 - 1.0, t0 + 21.5, sweeps)
    assert b["wall_s"] == pytest.approx(22.5)
    assert b["kernel_start_s"] == pytest.approx(3.0)  # handed over at -1, first cell at 2
    assert b["sweeps_s"] == 8.0 and b["tail_s"] == 2.0
    assert b["other_cells_s"] == pytest.approx(2.0 + 0.5)  # 10 s cell less its 8 s sweep
    assert b["figures_s"] == pytest.approx(3.0) and b["recordings_s"] == pytest.approx(5.0)
    assert b["finish_s"] == pytest.approx(1.0)
    assert b["accounted_s"] == pytest.approx(22.5) and b["gap"] == pytest.approx(0.0)
    assert b["executor"] == {"kind": "local", "workers": 2}
    # What is not measured shows as the gap: without the executed notebook, only the sweeps.
    bare = breakdown.notebook(None, t0, t0 + 20.0, sweeps)
    assert bare["accounted_s"] == pytest.approx(8.0) and bare["gap"] == pytest.approx(0.6)


def test_the_report_shows_the_breakdown_when_the_log_has_it():
    assert sections.time_section({"notebooks": {"02_qlearning": 12.0}}) == []
    b = {
        "wall_s": 22.5,
        "kernel_start_s": 3.0,
        "sweeps_s": 8.0,
        "tail_s": 2.0,
        "figures_s": 3.0,
        "recordings_s": 5.0,
        "other_cells_s": 2.5,
        "finish_s": 1.0,
        "gap": 0.0,
        "executor": {"kind": "dask", "workers": 2},
    }
    lines = "\n".join(sections.time_section({"breakdown": {"02_qlearning": b}})).splitlines()
    header = next(line for line in lines if line.startswith("| notebook"))
    row = next(line for line in lines if line.startswith("| 02_qlearning"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    cells = dict(zip(cols, [c.strip() for c in row.strip("|").split("|")], strict=True))
    assert cells["sweeps, busy"] == "6" and cells["sweeps, tail"] == "2"
    assert cells["executor"] == "dask ×2" and cells["unaccounted"] == "0.0 %"


def test_a_sweep_outside_a_pipeline_records_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(paths.RESULTS_ENV, str(tmp_path))
    monkeypatch.delenv(sweep.PIPELINE_ENV, raising=False)
    specs = grid("qlearning", scenario="learnable", seeds=[0], episodes=2, iterations=20)
    sweep.run_sweep(specs, root=tmp_path / "runs", workers=1, progress=False)
    assert not (tmp_path / timing.TIMINGS).exists()
    monkeypatch.setenv(sweep.PIPELINE_ENV, "abc")
    sweep.run_sweep(specs, root=tmp_path / "runs", workers=1, progress=False, label="nb")
    (rec,) = timing.read("abc", "nb")
    assert rec["computed"] == 0 and rec["cached"] == 1 and rec["tail_s"] == 0.0


TINY = {"scenario": "learnable", "seeds": [0], "episodes": 3, "iterations": 100}


def test_a_tiny_pipelines_breakdown_sums_to_each_notebooks_wall_time(tmp_path, monkeypatch):
    """A real pipeline run (a kernel, its sweeps on 2 local workers, figures, recordings):
    the measured parts of each notebook add up to its wall time within 5 %."""
    monkeypatch.setenv(paths.RESULTS_ENV, str(tmp_path))
    monkeypatch.setenv("REPLICATION_WORKERS", "2")
    monkeypatch.delenv("DASK_SCHEDULER", raising=False)
    monkeypatch.setattr(pipeline.speed, "bare_step_us", lambda scenario: 1.0)
    log = pipeline.run(TINY, only=["02_qlearning"], stream=False)
    saved = json.loads((tmp_path / "pipeline.json").read_text())
    b = saved["breakdown"]["02_qlearning"]
    assert b["wall_s"] == pytest.approx(log["notebooks"]["02_qlearning"], rel=0.01)
    assert abs(b["accounted_s"] - b["wall_s"]) <= 0.05 * b["wall_s"]
    assert len(b["sweeps"]) == 2  # the sweep and the capped one
    assert b["sweeps"][0]["computed"] == 3  # alphas x seeds
    for s in b["sweeps"]:
        assert 0 <= s["tail_s"] <= s["compute_s"] <= s["wall_s"]
    assert b["executor"] == {"kind": "local", "workers": 2}
    assert b["kernel_start_s"] > 0 and b["figures_s"] > 0 and b["recordings_s"] > 0
    assert saved["executor"] == {"kind": "local", "workers": 2}
    assert not (tmp_path / timing.TIMINGS / saved["pipeline_id"]).exists()  # records merged
