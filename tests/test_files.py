"""Atomic outputs (one helper everywhere), the project's own temporary names, and the
per-run lock that lets two sweeps share the work."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import matplotlib.pyplot as plt
import pandas as pd
import pytest

from replication import files
from replication.outputs import figures, recording, report
from replication.runs import executors, spec, store, sweep

TINY = {"scenario": "learnable", "episodes": 4, "iterations": 40}


def _temps(d):
    return [p.name for p in d.rglob("*") if files.parse_temp(p.name)]


def test_atomic_path_replaces_only_when_the_write_completes(tmp_path):
    target = tmp_path / "out" / "table.csv"
    files.write_text(target, "old\n")
    with pytest.raises(RuntimeError):
        with files.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "old\n" and not _temps(tmp_path)
    with files.atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.name.endswith(".table.csv")
        assert not target.read_text() == "new\n"
        tmp.write_text("new\n")
    assert target.read_text() == "new\n" and not _temps(tmp_path)
    with pytest.raises(FileNotFoundError, match="nothing was written"):
        with files.atomic_path(tmp_path / "never.txt"):
            pass
    assert not (tmp_path / "never.txt").exists()


def test_write_table_by_suffix(tmp_path):
    t = pd.DataFrame({"a": [1, 2], "b": ["x", "y"]})
    pd.testing.assert_frame_equal(pd.read_csv(files.write_table(t, tmp_path / "t.csv")), t)
    pd.testing.assert_frame_equal(pd.read_parquet(files.write_table(t, tmp_path / "t.parquet")), t)


def test_a_failed_figure_save_leaves_no_partial_file(tmp_path, monkeypatch):
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    ax.set_title("x")  # the figure names its scenario
    real = fig.savefig

    def savefig(path, **kw):
        if kw.get("format") == "pdf":
            open(path, "wb").write(b"%PDF-1.4 half")
            raise OSError("No space left on device")
        return real(path, **kw)

    monkeypatch.setattr(fig, "savefig", savefig)
    with pytest.raises(OSError, match="No space"):
        figures.save(fig, "fig_x", pd.DataFrame({"a": [1]}), directory=tmp_path, scenario="x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig_x.png"]  # complete, renamed


def test_report_and_recording_are_renamed_when_complete(tmp_path):
    path = report.write("# Report\n", tmp_path / "REPORT.md")
    assert path.read_text() == "# Report\n" and not _temps(tmp_path)
    rrd = tmp_path / "rec.rrd"
    with pytest.raises(RuntimeError):
        with recording.Recording(rrd):
            assert _temps(tmp_path) and not rrd.exists()  # written under a temporary name
            raise RuntimeError("interrupted")
    assert not rrd.exists() and not _temps(tmp_path)  # an interrupted recording is dropped
    with recording.Recording(rrd):
        pass
    assert rrd.is_file() and not _temps(tmp_path)


def test_clean_stale_removes_only_temporaries_of_dead_processes(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    mine = tmp_path / files.temp_name("a.png")
    theirs = tmp_path / mine.name.replace(f".{os.getpid()}.", f".{dead.pid}.", 1)
    other_host = tmp_path / ".replication-tmp.elsewhere.1.abcd.b.png"
    for p in (mine, theirs, other_host):
        p.write_bytes(b"x")
    users = ["a.png", ".replication-notes", ".replication-tmp.notes", ".tmp-x"]
    for name in users:
        (tmp_path / name).write_text("user")
    assert files.clean_stale(tmp_path) == [theirs]
    assert {p.name for p in tmp_path.iterdir()} == {mine.name, other_host.name, *users}
    assert files.parse_temp(".replication-tmp.notes") is None


def test_ensure_writable_names_the_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(files.StorageError, match="directory 'runs' is .*allowed: a directory"):
        files.ensure_writable(blocker / "runs", "runs")


def test_file_lock_excludes_a_second_holder_until_released(tmp_path):
    a, b = files.FileLock(tmp_path / "k"), files.FileLock(tmp_path / "k")
    assert a.acquire(blocking=False) and a.held
    assert not b.acquire(blocking=False)
    a.release()
    assert b.acquire(blocking=False)
    b.release()


def _specs():
    return spec.grid("qlearning", seeds=[0, 1], vary={"alpha": [0.7, 0.8]}, gamma=0.999, **TINY)


@pytest.mark.parametrize("finishes", [True, False], ids=["other-finishes", "other-dies"])
def test_a_run_locked_by_another_process_is_waited_for_not_computed_twice(tmp_path, finishes):
    root = tmp_path / "runs"
    specs = _specs()
    busy = specs[1]
    other = store.lock(root, busy.key)  # "another process" computing one run
    assert other.acquire(blocking=False)
    result = {}
    t = threading.Thread(
        target=lambda: result.update(
            table=sweep.run_sweep(specs, root=root, workers=1, progress=False)
        )
    )
    t.start()
    deadline = time.monotonic() + 60
    while not all(store.is_complete(root / s.key) for s in specs if s is not busy):
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(0.2)
    assert not (root / busy.key).exists()  # waiting, not computing it
    if finishes:
        store.commit(root, busy, executors.compute(busy))
    other.release()
    t.join(60)
    computed = result["table"].attrs["sweep"]["computed"]
    assert (busy.key in computed) is not finishes  # computed here only if the other died
    assert len(computed) == 3 + (not finishes)
    assert all(store.problem(root / s.key, s) is None for s in specs)


# --- issue 20: liveness by lock, files read only once checked --------------------------------
_WRITER_OF_ANOTHER_NAMESPACE = """
import sys, time
from replication import files
files.os.getpid = lambda: int(sys.argv[2])  # the pid its own namespace gave it
f = files.AtomicFile(sys.argv[1])
print(f.tmp.name, flush=True)
time.sleep(600)
"""


def test_a_temporary_is_stale_only_once_its_writer_lets_go_of_its_lock(tmp_path):
    """A live writer whose temporary names a pid that is not running here (as in another
    container of the same hostname): its lock keeps it; once it is gone, it is cleaned."""
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    writer = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _WRITER_OF_ANOTHER_NAMESPACE,
            str(tmp_path / "x.rrd"),
            str(dead.pid),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        name = writer.stdout.readline().strip()
        assert files.parse_temp(name)[1] == dead.pid  # a pid that is no process here
        assert not files.is_stale(tmp_path / name)
        assert files.clean_stale(tmp_path) == [] and (tmp_path / name).is_file()
    finally:
        writer.kill()
        writer.wait()
    assert files.is_stale(tmp_path / name)
    assert files.clean_stale(tmp_path) == [tmp_path / name]


def test_the_temporaries_of_this_process_are_locked_while_written(tmp_path):
    f = files.AtomicFile(tmp_path / "a.csv")
    d = files.Temporary(tmp_path / "run", directory=True)
    assert files.is_held(f.tmp) and files.is_held(d.tmp)  # a probe from another descriptor
    f.tmp.write_text("x\n")
    f.commit()
    d.discard()
    assert (tmp_path / "a.csv").read_text() == "x\n" and not files.is_held(tmp_path / "a.csv")
    assert not d.tmp.exists() and not _temps(tmp_path)


def test_read_regular_checks_type_and_size_before_reading(tmp_path):
    good = tmp_path / "good"
    good.write_bytes(b"12345")
    assert files.read_regular(good, size=5) == b"12345"
    with pytest.raises(OSError, match="5 bytes, not 4"):
        files.read_regular(good, size=4)
    with pytest.raises(OSError, match="too large"):
        files.read_regular(good, limit=4)
    link = tmp_path / "zero"
    link.symlink_to("/dev/zero")
    with pytest.raises(OSError, match="a symlink, not a regular file"):
        files.read_regular(link)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    with pytest.raises(OSError, match="not a regular file"):
        files.read_regular(fifo)  # opened without blocking, refused before any read
    assert time.monotonic() - t0 < 1
    with pytest.raises(OSError, match="not a regular file"):
        files.read_regular("/dev/zero")


def test_a_lock_names_its_holder_and_beats_while_held(tmp_path, monkeypatch):
    monkeypatch.setattr(files, "HEARTBEAT_S", 0.2)
    lock = files.FileLock(tmp_path / "k")
    assert lock.acquire(record={"what": "a test"})
    who = files.holder(lock.path)
    assert who["pid"] == os.getpid() and who["what"] == "a test"
    first = lock.path.stat().st_mtime_ns
    deadline = time.monotonic() + 5  # the heartbeat thread may be in a sleep of 2 s
    while lock.path.stat().st_mtime_ns == first:
        assert time.monotonic() < deadline, "no heartbeat"
        time.sleep(0.05)
    assert files.silent_for(lock.path) < 1.0
    lock.release()
    time.sleep(1.0)
    assert files.silent_for(lock.path) > 0.6  # released: no more heartbeats


def test_a_write_that_fails_names_the_final_path(tmp_path):
    """A write error with no file name (ENOSPC from a writer's write()) gets the path."""
    with pytest.raises(OSError) as err:
        with files.atomic_path(tmp_path / "fig.pdf"):
            raise OSError(28, "No space left on device")
    assert err.value.errno == 28 and err.value.filename == str(tmp_path / "fig.pdf")
    assert not _temps(tmp_path)
