"""The fault suite of issue 8: a run cache that cannot lie, no orphans, no partial file.

On tiny sweeps, each fault is injected and the outcome checked against an uninterrupted
run: the same results, no process of the run left, no partial file under a final name,
and no file outside the project's own names touched.

* every cached file (``spec.json``, ``run.json``, ``episodes.parquet``, ``state.npz``,
  ``state.pt``, ``meta.json``) truncated, emptied, swapped with another run's and edited;
* ``runs/`` (and the results directory) made read-only;
* ``kill -9`` at three moments: the pipeline while its pool computes, a sweep in the
  middle of writing a run directory, the pipeline while it writes a recording;
* two pipelines at once on one results directory.

Marked ``faults`` (part of ``make test``: about two minutes on two cores). The pipeline
faults run together on one xdist worker (``xdist_group``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from replication import files
from replication.paper import experiments, settings
from replication.runs import spec, store, sweep

pytestmark = pytest.mark.faults

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable

# --- what a user keeps in the results tree: never the project's to touch -----------------
USER_FILES = {
    "notes.txt": "my notes",
    "figures/my_plot.png": "not a png of the project",
    "runs/deadbeef0123/thesis.tex": "chapter 1",  # 12 hex digits, no meta.json
    "runs/.tmp-foo/notes": "mine",  # the old temporary prefix
    "runs/notes.md": "about these runs",
    "recordings/.hidden": "x",
}


def plant_user_files(root: Path) -> dict[str, tuple[str, int]]:
    for rel, text in USER_FILES.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return {rel: ((root / rel).read_text(), (root / rel).stat().st_mtime_ns) for rel in USER_FILES}


def assert_user_files_untouched(root: Path, planted: dict) -> None:
    now = {rel: ((root / rel).read_text(), (root / rel).stat().st_mtime_ns) for rel in planted}
    assert now == planted


def temporaries(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if files.parse_temp(p.name))


def assert_no_partial_file(root: Path) -> None:
    """Every final name in the tree holds a complete file (temporary names are marked)."""
    users = {str(Path(u).parents[i]) for u in USER_FILES for i in range(len(Path(u).parts) - 1)}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if any(files.parse_temp(part) for part in rel.parts) or str(rel) in USER_FILES:
            continue
        if any(
            str(rel) == u or str(rel).startswith(u + "/")
            for u in users - {"runs", "figures", "recordings", "."}
        ):
            continue
        if any(part in (store.QUARANTINE, store.LOCKS) for part in rel.parts):
            continue
        if p.is_dir() and p.parent.name == "runs" and re.fullmatch("[0-9a-f]{12}", p.name):
            meta, why = store._integrity(p)
            assert why is None, f"{rel}: {why}"
            continue
        if not p.is_file() or p.parent.parent.name == "runs":
            continue
        if p.suffix in (".ipynb", ".json"):
            json.loads(p.read_text())
        elif p.suffix == ".parquet":
            pd.read_parquet(p)
        elif p.suffix == ".csv":
            pd.read_csv(p)
        elif p.suffix == ".png":
            data = p.read_bytes()
            assert data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82"), rel
        elif p.suffix == ".pdf":
            assert p.read_bytes().rstrip().endswith(b"%%EOF"), rel
        elif p.suffix == ".rrd":
            from rerun.chunk import RrdReader

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                assert sum(1 for _ in RrdReader(str(p)).stream()) > 0
            assert not [w for w in caught if "footer" in str(w.message)], f"{rel} is truncated"


def project_processes(marker: str) -> list[tuple[int, str]]:
    """Live processes whose environment holds ``marker`` (every process of one run)."""
    want = marker.encode()
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            env = (p / "environ").read_bytes().split(b"\0")
            state = next(
                (
                    line
                    for line in (p / "status").read_text().splitlines()
                    if line.startswith("State:")
                ),
                "",
            )
        except OSError:
            continue
        if want in env and "zombie" not in state:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ")[:100].decode(errors="replace")
            out.append((int(p.name), cmd))
    return out


def assert_no_orphans(marker: str, within: float = 10.0) -> float:
    """Waits up to ``within`` s for every process of the run to be gone; returns the wait."""
    t0 = time.monotonic()
    while project_processes(marker):
        if time.monotonic() - t0 > within:
            left = project_processes(marker)
            for pid, _ in left:  # ours: clean up before failing
                os.kill(pid, signal.SIGKILL)
            pytest.fail(f"processes left {within:.0f} s after the kill: {left}")
        time.sleep(0.2)
    return time.monotonic() - t0


def comparable(table: pd.DataFrame) -> pd.DataFrame:
    return (
        table.drop(columns=["wall_time_s"]).sort_values(["key", "episode"]).reset_index(drop=True)
    )


# ==========================================================================================
# Every cached file: truncated, emptied, swapped, edited
# ==========================================================================================
CACHE_TINY = {"scenario": "learnable", "episodes": 4, "iterations": 40}


def _cache_specs():
    q = spec.grid("qlearning", seeds=[0], vary={"alpha": [0.7, 0.8]}, gamma=0.999, **CACHE_TINY)
    d = spec.grid("dqn", seeds=[0, 1], hidden=(4,), prefill=0, **CACHE_TINY)
    return q + d


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    root = tmp_path_factory.mktemp("pristine") / "runs"
    specs = _cache_specs()
    table = sweep.run_sweep(specs, root=root, workers=1, progress=False)
    return root, specs, comparable(table)


def _edit(path: Path) -> None:
    """A valid file with other contents (what a careless hand or tool would leave)."""
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        key = next(k for k in ("wall_time_s", "diverged_at", "key") if k in data)
        data[key] = 3 if key != "key" else "0123456789ab"
        path.write_text(json.dumps(data, indent=2, sort_keys=True))
    elif path.suffix == ".parquet":
        t = pd.read_parquet(path)
        t.loc[0, "return"] += 1
        t.to_parquet(path, index=False)
    elif path.suffix == ".npz":
        with np.load(path) as z:
            arrays = {k: z[k].copy() for k in z.files}
        arrays["q"].flat[0] += 1.0
        np.savez(path, **arrays)
    elif path.suffix == ".pt":
        state = torch.load(path, weights_only=True)
        name = next(iter(state))
        state[name] = state[name] + 1.0
        torch.save(state, path)


def _fault(root: Path, target: spec.RunSpec, partner, name: str, kind: str) -> list[str]:
    """Applies the fault; returns the keys it spoils."""
    a = root / target.key / name
    if kind == "truncate":
        a.write_bytes(a.read_bytes()[: len(a.read_bytes()) // 2])
    elif kind == "empty":
        a.write_bytes(b"")
    elif kind == "edit":
        _edit(a)
    elif kind == "swap":
        b = root / partner.key / name
        da, db = a.read_bytes(), b.read_bytes()
        a.write_bytes(db)
        b.write_bytes(da)
        return sorted([target.key, partner.key])
    return [target.key]


FILES = {
    "qlearning": ("spec.json", "run.json", "episodes.parquet", "state.npz", "meta.json"),
    "dqn": ("state.pt",),
}
FAULTS = [
    (k, name, fault)
    for k, names in FILES.items()
    for name in names
    for fault in ("truncate", "empty", "swap", "edit")
]


@pytest.mark.parametrize("kind, name, fault", FAULTS, ids=[f"{k}-{n}-{f}" for k, n, f in FAULTS])
def test_a_spoiled_cached_file_is_quarantined_named_and_recomputed(
    pristine, tmp_path, kind, name, fault
):
    src, specs, expected = pristine
    root = tmp_path / "runs"
    shutil.copytree(src, root)
    planted = plant_user_files(tmp_path)
    runs = [s for s in specs if s.kind == kind]
    spoiled = _fault(root, runs[0], runs[1], name, fault)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = sweep.run_sweep(specs, root=root, workers=1, progress=False)
    lines = [str(w.message) for w in caught if issubclass(w.category, store.CacheWarning)]
    assert len(lines) == len(spoiled)  # one warning line per spoiled run, naming its key
    named = sorted(re.search(r"\[([0-9a-f]{12})\] failed its check", m).group(1) for m in lines)
    assert named == spoiled and not any("\n" in m for m in lines)
    assert sorted(table.attrs["sweep"]["computed"]) == spoiled
    pd.testing.assert_frame_equal(comparable(table), expected)  # as if nothing happened
    moved = sorted(p.name.split(".")[0] for p in (root / store.QUARANTINE).iterdir())
    assert moved == spoiled  # moved aside, not deleted
    assert all(store.problem(root / s.key, s) is None for s in specs)
    assert not temporaries(tmp_path)
    assert_user_files_untouched(tmp_path, planted)


def test_a_run_whose_spec_is_not_the_one_asked_for_is_not_used(pristine, tmp_path):
    """A directory renamed to another run's key: every checksum matches, the spec does not."""
    src, specs, expected = pristine
    root = tmp_path / "runs"
    shutil.copytree(src, root)
    a, b = specs[0], specs[1]
    shutil.rmtree(root / b.key)
    shutil.copytree(root / a.key, root / b.key)
    assert store._integrity(root / b.key)[1] is None
    assert "meta.json is run" in store.problem(root / b.key, b)
    with pytest.warns(store.CacheWarning, match=rf"\[{b.key}\] failed its check"):
        table = sweep.run_sweep(specs, root=root, workers=1, progress=False)
    assert table.attrs["sweep"]["computed"] == [b.key]
    pd.testing.assert_frame_equal(comparable(table), expected)


def test_loading_a_spoiled_run_names_it_and_the_report_path_skips_it(pristine, tmp_path):
    src, specs, _ = pristine
    root = tmp_path / "runs"
    shutil.copytree(src, root)
    (root / specs[0].key / "episodes.parquet").write_bytes(b"")
    with pytest.warns(store.CacheWarning, match=specs[0].key):
        with pytest.raises(spec.SweepError, match=rf"\[{specs[0].key}\] failed its check"):
            store.load_table(specs, root=root)
    # A garbage spec.json (it crashed the report notebook): quarantined, the rest read.
    (root / specs[1].key / "spec.json").write_text("{garbage")
    with pytest.warns(store.CacheWarning, match=specs[1].key):
        stored = store.read_all(root)
    assert {s.key for s in stored} == {s.key for s in specs[2:]}
    assert len(store.run_info(stored, root)) == 2


def test_a_foreign_directory_under_a_runs_key_is_moved_aside_not_deleted(tmp_path):
    root = tmp_path / "runs"
    s = _cache_specs()[0]
    (root / s.key).mkdir(parents=True)
    (root / s.key / "thesis.tex").write_text("chapter 1")
    with pytest.warns(store.CacheWarning, match=s.key):
        sweep.run_sweep([s], root=root, workers=1, progress=False)
    assert store.problem(root / s.key, s) is None
    (kept,) = (root / store.QUARANTINE).iterdir()
    assert (kept / "thesis.tex").read_text() == "chapter 1"


# ==========================================================================================
# A read-only runs directory (and results directory)
# ==========================================================================================
_SWEEP_AS_USER = textwrap.dedent(
    """
    import sys
    from replication.runs import executors, spec, sweep
    def compute(*args, **kwargs):
        sys.exit(99)  # reached only if the sweep started computing
    executors.compute = compute
    specs = spec.grid("qlearning", seeds=[0], vary={"alpha": [0.7, 0.8]}, gamma=0.999,
                      scenario="learnable", episodes=4, iterations=40)
    specs += spec.grid("dqn", seeds=[0, 1], hidden=(4,), prefill=0,
                       scenario="learnable", episodes=4, iterations=40)
    table = sweep.run_sweep(specs, root=sys.argv[1], workers=1, progress=False)
    table.to_parquet(sys.argv[2], index=False)
    """
)
#: Linux capabilities that let root ignore permission bits (DAC_OVERRIDE, DAC_READ_SEARCH,
#: FOWNER), and prctl's PR_CAPBSET_DROP.
_ROOT_OVERRIDES, _PR_CAPBSET_DROP = (1, 2, 3), 24


def _drop_root_overrides() -> None:
    import ctypes

    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    for cap in _ROOT_OVERRIDES:
        libc.prctl(_PR_CAPBSET_DROP, cap, 0, 0, 0)


def _as_read_only_user(args, **env):
    """Runs a command that read-only permission bits stop: as root (which chmod alone does
    not stop) without the capabilities that override them."""
    kw = {"preexec_fn": _drop_root_overrides} if os.geteuid() == 0 else {}
    env = dict(os.environ, **env)
    return subprocess.run(
        args, cwd=REPO, env=env, capture_output=True, text=True, timeout=300, **kw
    )


def _read_only(path: Path) -> None:
    for p in [path, *path.rglob("*")]:
        p.chmod(0o555 if p.is_dir() else 0o444)


def test_read_only_runs_fail_before_compute_and_cached_runs_still_load(pristine, tmp_path):
    src, specs, expected = pristine
    out = tmp_path / "t.parquet"
    # Nothing cached, runs/ not writable: a named error before any compute (not exit 99).
    empty = tmp_path / "empty-runs"
    empty.mkdir()
    _read_only(empty)
    proc = _as_read_only_user([PY, "-c", _SWEEP_AS_USER, str(empty), str(out)])
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "StorageError: directory 'runs' is" in proc.stderr
    assert "allowed: a directory this process can write" in proc.stderr
    assert list(empty.iterdir()) == []
    # Everything cached, runs/ read-only: the sweep reads it as it is.
    cached = tmp_path / "cached-runs"
    shutil.copytree(src, cached)
    _read_only(cached)
    before = sorted((str(p), p.stat().st_mtime_ns) for p in cached.rglob("*"))
    proc = _as_read_only_user([PY, "-c", _SWEEP_AS_USER, str(cached), str(out)])
    assert proc.returncode == 0, proc.stderr[-2000:]
    pd.testing.assert_frame_equal(comparable(pd.read_parquet(out)), expected)
    assert sorted((str(p), p.stat().st_mtime_ns) for p in cached.rglob("*")) == before


def test_read_only_results_fail_at_the_door_with_one_message(tmp_path):
    results = tmp_path / "results"
    results.mkdir()
    (results / "figures").mkdir()
    _read_only(results)
    args = [PY, "-m", "replication.pipeline", "--quick", "--quiet"]
    proc = _as_read_only_user(args, REPLICATION_RESULTS=str(results))
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr  # the error handler no longer fails itself
    assert "StorageError: directory 'results' is" in proc.stderr
    assert "executed notebook" not in proc.stderr  # none was written
    assert sorted(p.name for p in results.rglob("*")) == ["figures"]


# ==========================================================================================
# kill -9 at three moments, two pipelines at once
# ==========================================================================================
SEEDS, EPISODES, ITERATIONS = [0, 1], 300, 1000  # 6 runs of about 2 s: a sweep to interrupt
ARGS = ["--only", "02_qlearning", "--seeds", *map(str, SEEDS), "--episodes", str(EPISODES)]
ARGS += ["--iterations", str(ITERATIONS), "--scenario", "learnable"]  # not --quiet: lines watched


def _pipeline_specs():
    return experiments.specs(settings.FIG4_QLEARNING, "learnable", SEEDS, EPISODES, ITERATIONS)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The table notebook 02 writes, from a sweep that nothing interrupted."""
    root = tmp_path_factory.mktemp("uninterrupted") / "runs"
    return comparable(sweep.run_sweep(_pipeline_specs(), root=root, workers=1, progress=False))


class Pipeline:
    """``python -m replication.pipeline`` in its own session, its output collected."""

    def __init__(self, results: Path, args=ARGS, workers: int = 2):
        self.marker = f"REPLICATION_RESULTS={results}"
        env = dict(os.environ, REPLICATION_RESULTS=str(results))
        env.update(REPLICATION_WORKERS=str(workers), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [PY, "-u", "-m", "replication.pipeline", *args],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, condition, timeout: float = 240.0, what: str = "") -> None:
        t0 = time.monotonic()
        while not condition():
            if self.proc.poll() is not None:
                pytest.fail(f"the pipeline ended before {what}:\n{self.text[-3000:]}")
            if time.monotonic() - t0 > timeout:
                self.kill()
                pytest.fail(f"{what} not reached in {timeout:.0f} s:\n{self.text[-3000:]}")
            time.sleep(0.02)

    def kill(self) -> None:
        """kill -9 of the pipeline process alone (its kernel is in a session of its own)."""
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self._reader.join(5)

    def finish(self, timeout: float = 300.0) -> int:
        code = self.proc.wait(timeout)
        self._reader.join(5)
        return code


def _done_lines(text: str) -> int:
    return len(re.findall(r"\[02_qlearning\] \d+/\d+ done", text))


#: The runs of notebook 02 at the pipelines' settings: 3 alphas x 2 seeds, at the cap and
#: again at the 200-iteration cap the paper writes as Q-learning's maximum.
RUNS_02 = 2 * 3 * 2


_SWEEP_KILLED_IN_COMMIT = textwrap.dedent(
    """
    import os, signal, sys
    from replication.paper import experiments, settings
    from replication.runs import store, sweep
    written = []
    original = store._write
    def write(path, data):
        original(path, data)
        written.append(path.name)
        if written.count("run.json") == 1:  # the first run directory: half written
            os.kill(os.getpid(), signal.SIGKILL)
    store._write = write
    specs = experiments.specs(settings.FIG4_QLEARNING, "learnable", [0, 1], 300, 1000)
    sweep.run_sweep(specs, root=sys.argv[1], workers=2, progress=False)
    """
)


@pytest.mark.xdist_group("pipeline-faults")
def test_kill_9_at_three_moments_leaves_no_orphan_no_partial_file(tmp_path, uninterrupted):
    results = tmp_path / "results"
    planted = plant_user_files(results)
    marker = f"REPLICATION_RESULTS={results}"

    # Moment 1: the pipeline, while its kernel's pool computes (one run committed).
    p = Pipeline(results)
    p.wait_for(lambda: _done_lines(p.text) >= 1, what="the first finished run")
    p.kill()
    waited = assert_no_orphans(marker)
    assert waited < 8.0  # the pool workers die with the kernel, the kernel with the pipeline
    assert_no_partial_file(results)
    done = [d for d in (results / "runs").iterdir() if re.fullmatch("[0-9a-f]{12}", d.name)]
    assert 1 <= len(done) < 6

    # Moment 2: a sweep (workers=2) killed in the middle of writing a run directory.
    env = dict(os.environ, REPLICATION_RESULTS=str(results))
    proc = subprocess.run(
        [PY, "-c", _SWEEP_KILLED_IN_COMMIT, str(results / "runs")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert_no_orphans(marker)
    assert temporaries(results / "runs")  # the half-written run: under a temporary name only
    assert_no_partial_file(results)

    # Moment 3: the pipeline and its kernel (as the OOM killer would) while the kernel
    # writes the recording. (Killed alone, the pipeline's kernel notices within a second
    # and exits, often after finishing the file: complete either way.)
    p = Pipeline(results)
    rec_dir = results / "recordings"
    p.wait_for(
        lambda: (
            rec_dir.is_dir()
            and any(n.endswith("02_qlearning.rrd") for n in map(str, temporaries(rec_dir)))
        ),
        what="the recording being written",
    )
    for pid, cmd in project_processes(marker):
        if "ipykernel_launcher" in cmd:
            os.kill(pid, signal.SIGKILL)
    p.kill()
    assert_no_orphans(marker)
    assert not (rec_dir / "02_qlearning.rrd").exists()  # never a partial recording
    assert [t for t in temporaries(rec_dir) if t.endswith("02_qlearning.rrd")]  # killed mid-write
    assert_no_partial_file(results)

    # Resumed: the results of an uninterrupted run, nothing recomputed twice, all clean.
    p = Pipeline(results)
    assert p.finish() == 0, p.text[-3000:]
    assert_no_orphans(marker)
    table = pd.read_parquet(results / "data/02_qlearning_episodes.parquet")
    pd.testing.assert_frame_equal(comparable(table), uninterrupted)
    assert (results / "recordings/02_qlearning.rrd").is_file()
    assert not re.search("^report:", p.text, re.M)  # --only 02_qlearning writes no report
    assert f"({RUNS_02} run directories)" in p.text
    assert not temporaries(results)
    assert_no_partial_file(results)
    assert_user_files_untouched(results, planted)


@pytest.mark.xdist_group("pipeline-faults")
def test_two_pipelines_at_once_share_the_work(tmp_path, uninterrupted):
    results = tmp_path / "results"
    planted = plant_user_files(results)
    a, b = Pipeline(results), Pipeline(results)
    assert a.finish() == 0, a.text[-3000:]
    assert b.finish() == 0, b.text[-3000:]
    assert _done_lines(a.text) + _done_lines(b.text) == RUNS_02  # each run computed once
    assert "another process is computing" in a.text + b.text
    table = pd.read_parquet(results / "data/02_qlearning_episodes.parquet")
    pd.testing.assert_frame_equal(comparable(table), uninterrupted)
    assert_no_orphans(f"REPLICATION_RESULTS={results}")
    assert not temporaries(results)
    assert_no_partial_file(results)
    assert_user_files_untouched(results, planted)
