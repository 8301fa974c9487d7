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

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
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


def _interruptible() -> None:
    """In the child: Ctrl-C as at a terminal, even when the tests run as a background job
    (whose shell starts every child with SIGINT ignored, inherited by what they start)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Pipeline:
    """``python -m replication.pipeline`` in its own session, its output collected."""

    def __init__(self, results: Path, args=ARGS, workers: int = 2, as_given: str | None = None):
        self.marker = f"REPLICATION_RESULTS={results}"  # its kernels' (absolute)
        env = dict(os.environ, REPLICATION_RESULTS=as_given or str(results))
        env.update(REPLICATION_WORKERS=str(workers), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [PY, "-u", "-m", "replication.pipeline", *args],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_interruptible,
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
    """Of one settings and code, they share the results directory (runs computed once).
    The second names it by a path relative to where it starts (the repository): its
    kernels, in notebooks/, write the same tree (a relative path split it in two)."""
    results = tmp_path / "results"
    planted = plant_user_files(results)
    relative = os.path.relpath(results, REPO)
    a, b = Pipeline(results), Pipeline(results, as_given=relative)
    assert a.finish() == 0, a.text[-3000:]
    assert b.finish() == 0, b.text[-3000:]
    assert _done_lines(a.text) + _done_lines(b.text) == RUNS_02  # each run computed once
    assert "another process is computing" in a.text + b.text
    assert f"results:     {results}" in b.text
    assert not (REPO / "notebooks" / relative).resolve().exists()  # not the kernels' own tree
    table = pd.read_parquet(results / "data/02_qlearning_episodes.parquet")
    pd.testing.assert_frame_equal(comparable(table), uninterrupted)
    assert_no_orphans(f"REPLICATION_RESULTS={results}")
    assert not temporaries(results)
    assert_no_partial_file(results)
    assert_user_files_untouched(results, planted)


# ==========================================================================================
# Issue 20: the faults a careful user tried from outside
# ==========================================================================================
def _run(args, timeout=300, **kw):
    return subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=timeout, **kw)


def _env(results: Path, **extra) -> dict[str, str]:
    return dict(os.environ, REPLICATION_RESULTS=str(results), PYTHONUNBUFFERED="1", **extra)


# --- make, killed or signalled alone --------------------------------------------------------
def _make_is_ready() -> str | None:
    """Why ``make replicate`` cannot run here without rebuilding the venv, or None."""
    if shutil.which("make") is None:
        return "no make on this machine"
    targets = [".venv/.installed", ".venv/etc/ipython/ipython_kernel_config.py"]
    if _run(["make", "-q", *targets], timeout=30).returncode != 0:
        return "the venv is out of date (make venv first): make replicate would rebuild it"
    return None


class Make(Pipeline):
    """``make replicate`` on tiny settings, in a session of its own (make is the leader)."""

    def __init__(self, results: Path):
        self.marker = f"REPLICATION_RESULTS={results}"
        args = ["make", "--no-print-directory", "replicate", "ONLY=02_qlearning", "SEEDS=0 1"]
        args += [f"EPISODES={EPISODES}", f"ITERATIONS={ITERATIONS}", "SCENARIO=learnable"]
        self.proc = subprocess.Popen(
            args,
            cwd=REPO,
            env=_env(results, REPLICATION_WORKERS="2"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            preexec_fn=_interruptible,
        )
        self.lines = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()


@pytest.mark.xdist_group("make-faults")
@pytest.mark.parametrize("sig", ["SIGKILL", "SIGINT", "SIGHUP"])
def test_make_killed_or_signalled_alone_leaves_no_process(tmp_path, sig):
    """``kill -9`` of make (the pipeline's parent-death signal), or SIGINT / SIGHUP to make
    alone (make then waits for its child: the pipeline sees it dying): no pipeline, kernel
    or worker goes on computing."""
    why = _make_is_ready()
    if why:
        pytest.skip(why)
    results = tmp_path / "results"
    m = Make(results)
    if sig == "SIGKILL":  # once the pool computes
        m.wait_for(lambda: "[02_qlearning] sweep:" in m.text, what="the sweep's first line")
        time.sleep(2)  # the pool's workers are starting
    else:  # once the kernel runs (the pipeline's part is the same whatever it computes)
        kernel = lambda: any("ipykernel_launcher" in c for _, c in project_processes(m.marker))  # noqa: E731
        m.wait_for(kernel, what="the notebook's kernel")
    os.kill(m.proc.pid, getattr(signal, sig))  # make alone: its own pid, not its group
    waited = assert_no_orphans(m.marker, within=20.0)
    assert waited < 15.0
    assert m.proc.wait(30) != 0
    m._reader.join(5)
    assert "Traceback" not in m.text
    assert_no_partial_file(results)


# --- one results directory, one pipeline at a time ------------------------------------------
_HOLD_RESULTS = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from replication.outputs.results_lock import ResultsLock
    ident = {"settings": {"scenario": "gazebo", "seeds": [0], "episodes": 1, "iterations": 1},
             "code_version": "0123456789abcdef", "source": "fedcba9876543210"}
    lock = ResultsLock(Path(sys.argv[1]), ident, "other")
    lock.acquire()
    print("held", flush=True)
    time.sleep(600)
    """
)


def test_a_pipeline_of_another_code_version_is_refused_or_waited_for(tmp_path):
    """The outputs have fixed names: a second pipeline of other settings or code would mix
    them into the first's. It is refused at once, naming the first; with --wait it waits,
    then runs."""
    results = tmp_path / "results"
    holder = subprocess.Popen(
        [PY, "-c", _HOLD_RESULTS, str(results)], cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        args = [PY, "-m", "replication.pipeline", *ARGS]
        proc = _run(args, timeout=120, env=_env(results))
        assert proc.returncode == 1, proc.stdout[-2000:] + proc.stderr[-2000:]
        assert "BusyError: the results directory" in proc.stderr
        assert f"in use by the pipeline of pid {holder.pid} on host" in proc.stderr
        assert "code version 0123456789abcdef" in proc.stderr
        assert "settings and code_version and source differ" in proc.stderr
        assert "--wait" in proc.stderr and "Traceback" not in proc.stderr
        assert not (results / "pipeline.json").exists()  # nothing of it was written
        waiting = Pipeline(results, args=[*ARGS, "--wait"])
        waiting.wait_for(lambda: "waiting: the results directory" in waiting.text, what="wait")
        time.sleep(2)
        assert "=== [1/1]" not in waiting.text
        holder.kill()
        holder.wait()
        waiting.wait_for(lambda: "=== [1/1] 02_qlearning ===" in waiting.text, what="its turn")
        os.kill(waiting.proc.pid, signal.SIGTERM)
        assert waiting.finish(60) == 128 + signal.SIGTERM
        assert_no_orphans(waiting.marker)
    finally:
        holder.kill()
        holder.wait()


def test_pipelines_of_one_identity_share_a_results_directory_others_do_not(tmp_path):
    from replication.outputs.results_lock import ResultsLock, identity
    from replication.validation import BusyError

    a_settings = {"scenario": "learnable", "seeds": [0, 1], "episodes": 5, "iterations": 50}
    b_settings = {**a_settings, "seeds": [0, 2]}
    a = ResultsLock(tmp_path, identity(a_settings), "a")
    a.acquire()
    same = ResultsLock(tmp_path, identity(dict(a_settings)), "same")
    same.acquire()  # the same settings and code: they share the work
    other = ResultsLock(tmp_path, identity(b_settings), "b")
    with pytest.raises(BusyError, match=r"in use by the pipeline of pid \d+ .* settings differ"):
        other.acquire()
    a.release()
    with pytest.raises(BusyError):
        other.acquire()  # the second of the first identity still writes
    same.release()
    other.acquire()  # now it is free
    other.release()
    assert not list((tmp_path / ResultsLock.DIR).glob("member-*"))


def _commit_with_info(root: Path, s, payload, **info) -> Path:
    return store.commit(root, s, {**payload, "info": {**payload["info"], **info}})


def test_the_floor_counts_this_pipelines_runs_of_its_code_version_and_no_garbage(tmp_path):
    """Runs of another pipeline, of another code version, or with a malformed or foreign
    run.json are not counted (they inflated the floor, or crashed the pipeline at its end)."""
    from replication.outputs import provenance
    from replication.runs import executors
    from replication.runs.code_version import CODE_VERSION

    root = tmp_path / "runs"
    specs = spec.grid("qlearning", seeds=list(range(6)), **CACHE_TINY)
    payload = executors.compute(specs[0])
    t0 = time.time()
    steps = int(payload["info"]["physics_steps"])
    common = {"committed_unix": t0 + 1, "code": CODE_VERSION, "workers": 2}
    _commit_with_info(root, specs[0], payload, pipeline="mine", **common)
    _commit_with_info(root, specs[1], payload, pipeline="mine", **common)
    _commit_with_info(root, specs[2], payload, pipeline="theirs", **common)
    _commit_with_info(
        root, specs[3], payload, **{**common, "code": "0ldc0de0ldc0de00"}, pipeline="mine"
    )
    # A run.json that is a list, with a meta.json that vouches for it (someone's tool).
    d = _commit_with_info(root, specs[4], payload, pipeline="mine", **common)
    (d / "run.json").write_text("[1, 2]")
    meta = json.loads((d / "meta.json").read_text())
    meta["files"]["run.json"] = store._checksum(b"[1, 2]")
    meta["digest"] = store._self_digest(meta)
    (d / "meta.json").write_text(json.dumps(meta))
    # A run.json edited to claim 10**12 steps for this pipeline (its checksum no longer holds).
    d = _commit_with_info(root, specs[5], payload, pipeline="mine", **common)
    info = json.loads((d / "run.json").read_text())
    (d / "run.json").write_text(json.dumps({**info, "physics_steps": 10**12}))
    # A foreign directory with a run.json and no meta.json.
    (root / "0123456789ab").mkdir()
    (root / "0123456789ab" / "run.json").write_text('{"physics_steps": "many"}')

    log = {"bare_step_us": 10.0, "started_unix": t0, "pipeline_id": "mine"}
    fl = provenance.floor(log, wall_s=100.0, root=root)
    assert fl["runs"] == 2 and fl["physics_steps"] == 2 * steps and fl["workers"] == 2
    assert fl["floor_s"] == pytest.approx(2 * steps * 10e-6 / 2)
    everyone = provenance.floor({**log, "pipeline_id": None}, wall_s=100.0, root=root)
    assert everyone["runs"] == 3  # an old log (no id): every vouched-for run of this code


# --- liveness by lock, not by pid -----------------------------------------------------------
_WRITE_IN_A_NEW_PID_NAMESPACE = textwrap.dedent(
    """
    import sys, time
    from replication import files
    f = files.AtomicFile(sys.argv[1])
    print(f.tmp.name, flush=True)
    time.sleep(600)
    """
)


def test_containers_sharing_a_hostname_keep_each_others_temporaries(tmp_path):
    """A writer in another pid namespace (a container of the same hostname), whose pid is
    not running here: its temporary was deleted by this side's start-up cleanup. Its lock
    says it is alive. Needs ``unshare --pid`` (skipped where not allowed)."""
    if (
        shutil.which("unshare") is None
        or _run(["unshare", "--pid", "--fork", "true"], 30).returncode
    ):
        pytest.skip("unshare --pid is not allowed on this machine")
    pid = next(p for p in range(300, 30000) if not Path(f"/proc/{p}").exists())
    # In the new namespace sh is pid 1, each /bin/true takes the next pid, python the last.
    script = (
        f'i=2; while [ $i -lt {pid} ]; do /bin/true; i=$((i+1)); done; "{PY}" -c "$0" "$1"; true'
    )
    target = tmp_path / "rec.rrd"
    writer = subprocess.Popen(
        ["unshare", "--pid", "--fork", "--kill-child", "sh", "-c", script,
         _WRITE_IN_A_NEW_PID_NAMESPACE, str(target)],
        cwd=REPO, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        name = writer.stdout.readline().strip()
        assert files.parse_temp(name)[1:] == (pid, "rec.rrd")  # its namespace's pid...
        assert not Path(f"/proc/{pid}").exists()  # ...which is no process here
        assert files.clean_stale(tmp_path) == [] and (tmp_path / name).exists()
    finally:
        writer.kill()  # unshare --kill-child: its namespace goes with it
        writer.wait()
    deadline = time.monotonic() + 10
    while files.clean_stale(tmp_path) != [tmp_path / name]:  # its writer gone: cleaned
        assert time.monotonic() < deadline, "the dead writer's temporary was kept"
        time.sleep(0.2)


# --- open files bounded whatever the sweep's size -------------------------------------------
_BIG_SWEEP = textwrap.dedent(
    """
    import os, resource, sys
    from replication.runs import executors, spec, sweep
    specs = spec.grid("qlearning", scenario="learnable", seeds=list(range(2000)), episodes=1,
                      iterations=20)
    real = executors.compute(specs[0])  # one real tiny run's files stand for each run's
    def canned(batch):
        out = []
        for s in batch:
            s = s if isinstance(s, spec.RunSpec) else spec.RunSpec.from_dict(s)
            out.append({"key": s.key, "files": real["files"], "info": {**real["info"], "key": s.key}})
        return out
    executors.compute_batch = canned
    most = [0]
    def count(spec_, run_dir):
        most[0] = max(most[0], len(os.listdir("/proc/self/fd")))
    table = sweep.run_sweep(specs, root=sys.argv[1], workers=1, progress=False, on_result=count)
    print("limit", resource.getrlimit(resource.RLIMIT_NOFILE)[0], "runs",
          table["key"].nunique(), "most open", most[0])
    """
)


def test_a_2000_run_sweep_keeps_its_open_files_few(tmp_path):
    """Under ``ulimit -n 256`` (it failed with "Too many open files" past about 1000 runs
    under 1024: one lock file was held open per run before any computed). Training is one
    real tiny run's files for each (what holds files open is the store, not the physics)."""
    if _run(["bash", "-c", "ulimit -n 256"], 30).returncode:
        pytest.skip("ulimit -n cannot be lowered here")
    root = Path("/dev/shm") if Path("/dev/shm").is_dir() else tmp_path
    runs = Path(tempfile.mkdtemp(dir=root)) / "runs"
    try:
        cmd = f'ulimit -n 256 && exec "{PY}" -c "$0" "$1"'
        proc = _run(["bash", "-c", cmd, _BIG_SWEEP, str(runs)], timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        limit, n, most = map(
            int, re.search(r"limit (\d+) runs (\d+) most open (\d+)", proc.stdout).groups()
        )
        assert (limit, n) == (256, 2000)
        assert most < 64  # the runs in flight and the interpreter's own, not one per run
        assert (
            not (runs / store.LOCKS).exists() or len(list((runs / store.LOCKS).iterdir())) == 2000
        )
    finally:
        shutil.rmtree(runs.parent, ignore_errors=True)


# --- a cluster that isn't open --------------------------------------------------------------
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_tls_dask_cluster_takes_only_clients_with_its_certificates(tmp_path, pristine):
    """The README's recipe for several machines: scheduler and worker with certificates of
    one CA (tools/dask_tls.py); a client with them gets the local results, one without is
    refused up front."""
    from replication.runs import executors
    from replication.validation import SettingError

    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    certs, other = tmp_path / "tls", tmp_path / "other-ca"
    for d in (certs, other):
        assert _run([PY, "tools/dask_tls.py", str(d)], 60).returncode == 0
    port, dask = _free_port(), str(Path(PY).parent / "dask")
    tls = ["--tls-ca-file", f"{certs}/ca.pem"]
    started = [
        subprocess.Popen(
            [dask, "scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard", *tls, "--tls-cert", f"{certs}/scheduler.pem",
             "--tls-key", f"{certs}/scheduler-key.pem"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
    ]  # fmt: skip
    address = f"tls://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while _run(
            [PY, "-c", f"import socket; socket.create_connection(('127.0.0.1', {port}))"], 30
        ).returncode:
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.5)
        started.append(
            subprocess.Popen(
                [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                 "--no-dashboard", *tls, "--tls-cert", f"{certs}/worker.pem",
                 "--tls-key", f"{certs}/worker-key.pem"],
                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
        )  # fmt: skip
        client_env = {
            "DASK_DISTRIBUTED__COMM__TLS__CA_FILE": f"{certs}/ca.pem",
            "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": f"{certs}/client.pem",
            "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": f"{certs}/client-key.pem",
        }
        strangers = {**client_env, "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT": f"{other}/client.pem",
                     "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY": f"{other}/client-key.pem"}  # fmt: skip
        saved = {k: os.environ.get(k) for k in [*client_env, executors.DASK_ENV]}
        try:
            os.environ.update(strangers, DASK_SCHEDULER=address)
            with pytest.raises(SettingError, match="that answers within"):
                executors.check_scheduler()  # a certificate of another CA: refused at once
            os.environ.update(client_env)
            assert executors.check_scheduler() == address
            qspecs = [s for s in pristine[1] if s.kind == "qlearning"]
            table = sweep.run_sweep(qspecs, root=tmp_path / "runs", progress=False)
        finally:
            for k, v in saved.items():
                os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
        assert table.attrs["sweep"]["executor"] == "dask"
        local = sweep.run_sweep(qspecs, root=tmp_path / "local", workers=1, progress=False)
        pd.testing.assert_frame_equal(comparable(table), comparable(local))
    finally:
        for p in reversed(started):
            p.kill()
            p.wait()


# --- cache files checked before they are read -----------------------------------------------
@pytest.mark.parametrize("kind", ["symlink to /dev/zero", "fifo", "meta.json to /dev/zero"])
def test_a_cached_file_that_is_not_a_regular_file_is_quarantined_unread(pristine, tmp_path, kind):
    """A symlink to /dev/zero exhausted memory and a FIFO hung the sweep: files were read
    before their type and size were checked."""
    src, specs, expected = pristine
    root = tmp_path / "runs"
    shutil.copytree(src, root)
    target = specs[0]
    name = "meta.json" if kind.startswith("meta") else "episodes.parquet"
    f = root / target.key / name
    f.unlink()
    if kind == "fifo":
        os.mkfifo(f)
    else:
        f.symlink_to("/dev/zero")
    result = {}

    def sweep_it():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result["table"] = sweep.run_sweep(specs, root=root, workers=1, progress=False)
        result["warnings"] = [str(w.message) for w in caught]

    t = threading.Thread(target=sweep_it, daemon=True)
    t.start()
    t.join(120)
    if t.is_alive():  # hung on the FIFO: release it, then fail
        with open(f, "wb"):
            pass
        pytest.fail("the sweep hung on a cached file")
    (line,) = [w for w in result["warnings"] if "failed its check" in w]
    assert f"{name} is unreadable" in line and target.key in line
    assert ("a symlink" in line) if kind != "fifo" else ("not a regular file" in line)
    assert result["table"].attrs["sweep"]["computed"] == [target.key]
    pd.testing.assert_frame_equal(comparable(result["table"]), expected)


def test_a_state_file_that_cannot_be_loaded_is_quarantined(pristine, tmp_path):
    """A state.pt that passes its checksum (meta.json rewritten to match) but is not a
    torch state: moved aside, named, and recomputed by the next sweep."""
    src, specs, expected = pristine
    root = tmp_path / "runs"
    shutil.copytree(src, root)
    dqn = next(s for s in specs if s.kind == "dqn")
    d = root / dqn.key
    garbage = b"PK\x03\x04 not a torch archive"
    (d / "state.pt").write_bytes(garbage)
    meta = json.loads((d / "meta.json").read_text())
    meta["files"]["state.pt"] = store._checksum(garbage)
    meta["digest"] = store._self_digest(meta)
    (d / "meta.json").write_text(json.dumps(meta))
    assert store.problem(d, dqn) is None  # every checksum holds
    with pytest.warns(
        store.CacheWarning, match=rf"\[{dqn.key}\] failed its check \(state.pt cannot be loaded"
    ):
        with pytest.raises(spec.SweepError, match="state.pt cannot be loaded"):
            store.load_policy(dqn, root)
    assert not d.exists() and len(list((root / store.QUARANTINE).iterdir())) == 1
    table = sweep.run_sweep(specs, root=root, workers=1, progress=False)
    assert table.attrs["sweep"]["computed"] == [dqn.key]
    pd.testing.assert_frame_equal(comparable(table), expected)
    assert store.load_policy(dqn, root) is not None


# --- a suspended holder ---------------------------------------------------------------------
_SLOW_SWEEP = textwrap.dedent(
    """
    import sys
    from replication.runs import spec, sweep
    specs = spec.grid("qlearning", scenario="learnable", seeds=[0], episodes=400, iterations=2000)
    sweep.run_sweep(specs, root=sys.argv[1], workers=1, progress=False)
    """
)


def test_a_suspended_sweep_does_not_make_another_wait_forever(tmp_path, monkeypatch):
    """SIGSTOP of the process computing a run: another sweep of that run waits while the
    holder's heartbeat goes on, and stops, naming it, once the heartbeat has stopped for
    STALL_S (here 4 s instead of 60)."""
    from replication.validation import BusyError

    root = tmp_path / "runs"
    holder = subprocess.Popen([PY, "-c", _SLOW_SWEEP, str(root)], cwd=REPO)
    try:
        specs = spec.grid(
            "qlearning", scenario="learnable", seeds=[0], episodes=400, iterations=2000
        )
        lock = root / store.LOCKS / specs[0].key
        deadline = time.monotonic() + 120
        while not (lock.exists() and files.is_held(lock)):
            assert time.monotonic() < deadline and holder.poll() is None
            time.sleep(0.1)
        os.kill(holder.pid, signal.SIGSTOP)
        monkeypatch.setattr(files, "STALL_S", 4.0)
        t0 = time.monotonic()
        with pytest.raises(
            BusyError,
            match=rf"run .* \[{specs[0].key}\] is held by pid {holder.pid} on host .* no sign of life for \d+ s .*kill -CONT {holder.pid}",
        ):
            sweep.run_sweep(specs, root=root, workers=1, progress=False)
        assert 4.0 < time.monotonic() - t0 < 30
    finally:
        holder.kill()
        holder.wait()


# --- interrupts print no noisy tracebacks ---------------------------------------------------
@pytest.mark.xdist_group("pipeline-faults")
def test_ctrl_c_of_the_pipeline_prints_one_line_no_traceback(tmp_path):
    results = tmp_path / "results"
    p = Pipeline(results)
    p.wait_for(lambda: "[02_qlearning] sweep:" in p.text, what="the sweep's first line")
    time.sleep(2)
    os.killpg(p.proc.pid, signal.SIGINT)  # what Ctrl-C sends: the whole foreground group
    assert p.finish(60) == 130
    assert "replicate interrupted after" in p.text
    assert "Traceback" not in p.text and "KeyboardInterrupt" not in p.text
    assert_no_orphans(p.marker)
    assert_no_partial_file(results)


_INTERRUPTED_SCRIPT = textwrap.dedent(
    """
    from replication.runs import spec, sweep
    specs = spec.grid("qlearning", scenario="learnable", seeds=[0, 1, 2, 3], episodes=400,
                      iterations=2000)
    print("sweeping", flush=True)
    sweep.run_sweep(specs, workers=2)
    """
)


def test_ctrl_c_of_a_sweep_script_leaves_no_worker_and_no_worker_traceback(tmp_path):
    results = tmp_path / "results"
    script = tmp_path / "interrupted.py"
    script.write_text(_INTERRUPTED_SCRIPT)
    proc = subprocess.Popen(
        [PY, str(script)], cwd=tmp_path, env=_env(results), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_interruptible,
    )  # fmt: skip
    assert proc.stdout.readline().strip() == "sweeping"
    marker = f"REPLICATION_RESULTS={results}"
    deadline = time.monotonic() + 120
    while len([c for _, c in project_processes(marker) if "multiprocessing" in c]) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.2)
    time.sleep(1)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGINT  # Python's own exit on an uncaught Ctrl-C
    assert err.count("Traceback") == 1 and err.rstrip().endswith(
        "KeyboardInterrupt"
    )  # the script's own
    assert "Process SpawnProcess" not in err
    assert_no_orphans(marker, within=5.0)


# --- a full disk ----------------------------------------------------------------------------
_FILL_THE_DISK = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    import numpy as np
    import rerun as rr
    from replication import files
    from replication.outputs import recording
    from replication.runs import executors, spec, store
    d = Path(sys.argv[1])
    s = spec.grid("qlearning", scenario="learnable", seeds=[0], episodes=3, iterations=20)[0]
    payload = executors.compute(s)
    (d / "filler").write_bytes(b"x" * (int(sys.argv[2])))
    def attempt(what, fn):
        try:
            fn()
            print(what, "wrote")
        except OSError as err:
            print(what, "OSError", err.errno, err.filename)
    attempt("bytes", lambda: files.write_bytes(d / "big.bin", b"y" * 2_000_000))
    attempt("run", lambda: store.commit(d / "runs", s, {**payload, "files": {**payload["files"], "episodes.parquet": b"z" * 2_000_000}}))
    def record():
        with recording.Recording(d / "rec.rrd") as rec:
            for i in range(5000):
                rec.rec.log("img", rr.Tensor(np.random.default_rng(i).random((20, 20))))
    attempt("recording", record)
    print("left", sorted(str(p.relative_to(d)) for p in d.rglob("*")))
    """
)


def test_a_full_disk_names_the_path_and_leaves_nothing_behind(tmp_path):
    """On a 4 MB tmpfs (a private mount namespace: ``unshare -m``; skipped where not
    allowed): a file, a run directory and a recording that do not fit each fail naming
    their path, and leave no temporary, no half run, no recording and no orphan .rbl."""
    disk = tmp_path / "disk"
    disk.mkdir()
    cmd = f'mount -t tmpfs -o size=4m tmpfs "{disk}" && exec "{PY}" -c "$0" "{disk}" 3000000'
    probe = _run(
        [
            "unshare",
            "-m",
            "--propagation",
            "private",
            "sh",
            "-c",
            f'mount -t tmpfs -o size=1m tmpfs "{disk}"',
        ],
        30,
    )
    if shutil.which("unshare") is None or probe.returncode:
        pytest.skip("a private tmpfs cannot be mounted here (unshare -m)")
    proc = _run(["unshare", "-m", "--propagation", "private", "sh", "-c", cmd, _FILL_THE_DISK], 300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert f"bytes OSError 28 {disk}/big.bin" in out
    assert re.search(rf"run OSError 28 {disk}/runs/[0-9a-f]{{12}}", out)
    assert f"recording OSError 5 {disk}/rec.rrd" in out
    assert "left ['filler', 'runs']" in out  # no temporary, no run, no .rrd, no .rbl


# --- direct papermill -----------------------------------------------------------------------
#: What the attacks would do if their code ran: create this file in the working directory.
_PWNED = "PWNED"
_BINARY = base64.b64encode(f'"+str(__import__("pathlib").Path("{_PWNED}").touch())+"'.encode())
PAPERMILL_ATTACKS = {
    "code in a name": ["-p", f"x=__import__('pathlib').Path('{_PWNED}').touch();y", "1"],
    "a YAML !!binary value": ["-y", f"seeds: !!binary {_BINARY.decode()}"],
}


@pytest.mark.parametrize("case", sorted(PAPERMILL_ATTACKS))
def test_direct_papermill_runs_no_injected_code(tmp_path, case):
    """The README's direct-papermill path with the ``replication`` kernel: papermill pastes
    a parameter's name, or a ``!!binary`` value, into the cell it injects; the kernel's
    guard refuses that cell before any of it runs."""
    config = Path(sys.prefix) / "etc/ipython/ipython_kernel_config.py"
    if "replication.parameters" not in (config.read_text() if config.is_file() else ""):
        pytest.skip(f"{config} does not load the guard: run make venv")
    nb = tmp_path / "02.ipynb"
    jupytext = str(Path(PY).parent / "jupytext")
    assert (
        _run(
            [jupytext, "--to", "ipynb", "-o", str(nb), "notebooks/02_qlearning.py"], 120
        ).returncode
        == 0
    )
    papermill = str(Path(PY).parent / "papermill")
    args = [papermill, str(nb), str(tmp_path / "out.ipynb"), *PAPERMILL_ATTACKS[case]]
    proc = subprocess.run(
        args,
        cwd=tmp_path,
        env=_env(tmp_path / "results"),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    assert "injected parameters were refused before they ran" in proc.stderr + proc.stdout
    assert not (tmp_path / _PWNED).exists()  # nothing of it ran
    assert not (tmp_path / "results" / "runs").exists()  # nor anything after it
