"""``tools/compare_runs.py``: two run stores compared run by run, a renamed field mapped."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from replication.runs import sweep
from replication.runs.spec import RunSpec

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tools"))

import compare_runs  # noqa: E402

RENAME = {"agent.target": "agent.goal_return"}


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """A store of two tiny runs, and its copy as a version that named the field ``target``."""
    root = tmp_path_factory.mktemp("stores")
    new = root / "new"
    specs = [RunSpec.make("qlearning", "learnable", 3, s, {"max_iterations": 50}) for s in (0, 1)]
    sweep.run_sweep(specs, root=new, progress=False)
    old = root / "old"
    shutil.copytree(new, old)
    for spec in old.glob("*/spec.json"):
        body = json.loads(spec.read_text())
        body["config"]["agent"]["target"] = body["config"]["agent"].pop("goal_return")
        spec.write_text(json.dumps(body))
    return old, new


def test_renamed_moves_a_dotted_field_and_refuses_an_absent_one():
    config = {"agent": {"target": None, "alpha": 0.7}, "seed": 0}
    out = compare_runs.renamed(config, RENAME)
    assert out == {"agent": {"goal_return": None, "alpha": 0.7}, "seed": 0}
    assert config["agent"] == {"target": None, "alpha": 0.7}  # the input is left alone
    with pytest.raises(KeyError):
        compare_runs.renamed(out, RENAME)


def test_a_renamed_field_pairs_the_runs_only_when_mapped(stores):
    old, new = stores
    n, same, problems = compare_runs.compare(old, new)
    assert (n, same) == (0, 0) and len(problems) == 2  # unmapped: both runs missing
    n, same, problems = compare_runs.compare(old, new, RENAME)
    assert (n, same, problems) == (2, 2, [])


def test_a_changed_table_is_a_difference_and_exits_1(stores, tmp_path):
    old, new = stores
    changed = tmp_path / "changed"
    shutil.copytree(new, changed)
    run = next(d for d in sorted(changed.iterdir()) if (d / "episodes.parquet").is_file())
    import pandas as pd

    table = pd.read_parquet(run / "episodes.parquet")
    table.loc[0, "return"] += 1.0
    table.to_parquet(run / "episodes.parquet")
    cmd = [sys.executable, str(REPO / "tools/compare_runs.py"), str(old), str(changed)]
    out = subprocess.run(
        [*cmd, "--rename", "agent.target=agent.goal_return"], capture_output=True, text=True
    )
    assert out.returncode == 1 and "table differs: " in out.stdout and "1 DIFFERENCES" in out.stdout
    bad = subprocess.run([*cmd, "--rename", "agent.target"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--rename takes OLD=NEW" in bad.stderr
