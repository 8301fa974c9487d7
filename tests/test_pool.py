"""The warm worker pool: one per process, reused by every sweep, replaced when it breaks.

Each case runs in a fresh interpreter (a script), so the pool under test is that script's
and no other test's pool is touched.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

PY = sys.executable

_SCRIPT = textwrap.dedent(
    """
    import json, os, signal, sys, time
    from pathlib import Path
    import numpy as np
    import pandas as pd
    from replication.runs import pool, store, sweep
    from replication.runs.spec import grid

    root = Path(sys.argv[1])
    tiny = {"scenario": "learnable", "episodes": 4, "iterations": 40}

    def specs(seeds):
        return grid("qlearning", seeds=seeds, **tiny)

    def swept(name, seeds, workers):
        table = sweep.run_sweep(specs(seeds), root=root / name, workers=workers, progress=False)
        pids = set()
        for key in table["key"]:
            pids.add(json.loads((root / name / key / "run.json").read_text())["pid"])
        numbers = {}  # each run's episodes without their timing, and its saved tables
        for key in table["key"]:
            eps = pd.read_parquet(root / name / key / "episodes.parquet")
            eps = eps.drop(columns=[c for c in eps.columns if "wall" in c])
            state = np.load(root / name / key / "state.npz")
            numbers[key] = [eps.to_json(), {k: state[k].tobytes().hex() for k in state.files}]
        return sorted(pids), numbers

    out = {}
    out["first"] = swept("a", [0, 1, 2, 3], 2)
    out["second"] = swept("a", [4, 5, 6, 7], 2)
    out["sweeps"] = pool.current().sweeps
    out["alone"] = swept("b", [0, 1, 2, 3, 4, 5, 6, 7], 1)  # in this process: no pool
    if sys.argv[2] == "kill":
        os.kill(out["second"][0][0], signal.SIGKILL)  # a warm worker dies while it waits
        time.sleep(2)
        out["after_kill"] = swept("c", [0, 1, 2, 3], 2)
    print("RESULT", json.dumps(out))
    """
)


def _run(tmp_path, mode: str) -> dict:
    proc = subprocess.run(
        [PY, "-c", _SCRIPT, str(tmp_path), mode], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def test_sweeps_of_one_process_reuse_its_pool_with_the_same_numbers(tmp_path):
    out = _run(tmp_path, "keep")
    first_pids, first = out["first"]
    second_pids, second = out["second"]
    assert len(first_pids) == 2 and first_pids == second_pids  # the same two workers
    assert out["sweeps"] == 2
    alone_pids, alone = out["alone"]
    assert len(alone_pids) == 1 and alone_pids[0] not in first_pids  # in the script itself
    assert {**first, **second} == alone  # a warm worker's numbers are a fresh process's


def test_a_pool_whose_worker_died_while_it_waited_is_replaced(tmp_path):
    out = _run(tmp_path, "kill")
    old_pids, _ = out["second"]
    new_pids, after = out["after_kill"]
    assert len(new_pids) == 2 and not set(new_pids) & set(old_pids)
    _, alone = out["alone"]
    assert all(alone[key] == value for key, value in after.items())
