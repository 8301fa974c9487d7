"""The cluster path: a real Dask cluster of separate processes on this machine (``dask
scheduler`` and ``dask worker --nthreads 1``) gives the local executor's tables, and the
cluster runner leaves no Dask process behind, however its command ends."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from replication.runs import cluster, sweep
from replication.runs.spec import grid
from replication.validation import SettingError

pytest.importorskip("dask.distributed")

TINY = {"scenario": "learnable", "episodes": 5, "iterations": 50}


def _specs():
    q = grid("qlearning", seeds=[0, 1], vary={"alpha": [0.7, 0.8]}, gamma=0.999, **TINY)
    dqn = grid("dqn", seeds=[0, 1, 2], hidden=(8, 8), gamma=0.9, alpha=0.7, prefill=100,
               memory=200, batch=20, **TINY)  # fmt: skip
    return q + dqn


def _comparable(table: pd.DataFrame) -> pd.DataFrame:
    return (
        table.drop(columns=["wall_time_s"]).sort_values(["key", "episode"]).reset_index(drop=True)
    )


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.slow
def test_a_separate_process_dask_cluster_gives_the_local_table(tmp_path):
    specs = _specs()
    local = sweep.run_sweep(
        specs, root=tmp_path / "local", executor="local", workers=2, progress=False
    )
    with cluster.Cluster(workers=2) as c:
        assert c.address.startswith("tcp://127.0.0.1:")
        remote = sweep.run_sweep(specs, root=tmp_path / "dask", address=c.address, progress=False)
        pids = [p.pid for p in c.procs]
        assert len(pids) == 3 and all(p.poll() is None for p in c.procs)
    assert remote.attrs["sweep"]["executor"] == "dask"
    assert sorted(remote.attrs["sweep"]["computed"]) == sorted(s.key for s in specs)
    pd.testing.assert_frame_equal(_comparable(local), _comparable(remote))
    for s in specs:  # computed in the workers, other processes than this one
        info = json.loads((tmp_path / "dask" / s.key / "run.json").read_text())
        assert info["pid"] != os.getpid() and info["workers"] == 2
    assert all(_gone(pid) for pid in pids)  # stopped on exit


#: The command the runner is given: it prints the pids of the scheduler, the workers and
#: their nannies.
PIDS = (
    "import os, time; from dask.distributed import Client; "
    "c = Client(os.environ['DASK_SCHEDULER']); "
    "print('PIDS', c.run_on_scheduler(os.getpid), "
    "*c.run(os.getpid).values(), *c.run(os.getppid).values(), flush=True); "
    "c.close(); time.sleep(float(os.environ.get('HOLD', '0')))"
)


def _interruptible() -> None:
    """In the child: Ctrl-C as at a terminal, even when the tests run as a background job."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _runner(hold: float) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "replication.runs.cluster",
            "--workers",
            "2",
            "--",
            sys.executable,
            "-c",
            PIDS,
        ],  # fmt: skip
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "HOLD": str(hold)},
        start_new_session=True,
        preexec_fn=_interruptible,
    )


def _pids(proc: subprocess.Popen) -> list[int]:
    for line in proc.stdout:
        if line.startswith("PIDS"):
            return [int(x) for x in line.split()[1:]]
    raise AssertionError("the command printed no pids")


@pytest.mark.slow
@pytest.mark.parametrize("ending", ["exit", "SIGTERM", "SIGINT"])
def test_the_cluster_runner_stops_every_dask_process_however_the_command_ends(ending):
    proc = _runner(0 if ending == "exit" else 120)
    pids = _pids(proc)
    assert len(pids) == 5 and not any(_gone(p) for p in pids)
    if ending == "SIGTERM":
        proc.send_signal(signal.SIGTERM)  # the runner alone
    elif ending == "SIGINT":
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the runner and its command
    code = proc.wait(timeout=60)
    proc.stdout.close()
    assert code == {"exit": 0, "SIGTERM": 128 + signal.SIGTERM, "SIGINT": 130}[ending]
    deadline = time.monotonic() + 5
    while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert all(_gone(p) for p in pids)


def test_a_cluster_of_no_workers_is_refused_before_anything_starts():
    with pytest.raises(SettingError, match="workers"):
        cluster.Cluster(workers=0)
    with pytest.raises(SystemExit):
        cluster.main(["--workers", "2"])  # no command after --
