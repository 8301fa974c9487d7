"""``python -m replication train --config``: one agent from a settings file, its curve,
its files; bad settings refused by key before anything runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from replication import cli, train
from replication.paper import experiments, settings
from replication.runs import sweep
from replication.runs.spec import RunSpec
from replication.runs.trained import save_trained
from replication.world import scenarios

REPO = Path(__file__).resolve().parents[1]
TINY = """\
kind: dqn
agent: {hidden: [8, 8], gamma: 0.9, alpha: 0.7}
scenario: learnable
overrides: {max_iterations: 50}
episodes: 5
seed: 2
"""


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    environ = {**os.environ, "REPLICATION_RESULTS": str(cwd / "results")}
    return subprocess.run(
        [sys.executable, "-m", "replication", *args],
        cwd=cwd,
        env=environ,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_train_prints_the_curve_and_saves_the_run(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY + f"output: {tmp_path / 'out'}\n")
    done = _cli("train", "--config", "tiny.yaml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("dqn alpha=0.7 gamma=0.9 hidden=8x8 learnable[max_iterations=50]")
    out = tmp_path / "out"
    assert lines[-1] == f"saved: {out} (episodes.parquet, meta.json, settings.yaml, state.pt)"
    assert (out / "settings.yaml").read_text().startswith(TINY)
    saved = pd.read_parquet(out / "episodes.parquet")
    scenario = scenarios.get("learnable", max_iterations=50)
    same = train.train("dqn", scenario, 5, 2, hidden=(8, 8), gamma=0.9, alpha=0.7)
    pd.testing.assert_frame_equal(
        saved.drop(columns="wall_time_s"), same.table.drop(columns="wall_time_s")
    )
    # one curve row per episode (5 < 10 slices): the episode's return, full or not, epsilon
    rows = [line.split() for line in lines[2:7]]
    assert [r[0] for r in rows] == ["1", "2", "3", "4", "5"]
    assert [float(r[1]) for r in rows] == saved["return"].astype(float).tolist()
    assert [float(r[2]) for r in rows] == saved["truncated"].astype(float).tolist()
    np.testing.assert_allclose([float(r[3]) for r in rows], saved["epsilon"], rtol=2e-3)
    assert not list((tmp_path / "results").glob("runs/*"))  # the run store is not touched


def test_the_default_output_is_build_train_stem_seed_and_seed_overrides(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    s = cli.read_settings(tmp_path / "tiny.yaml", seed=7)
    assert s.output == Path("build/train/tiny/seed-7") and s.spec.seed == 7


def test_learning_curve_slices_by_hand():
    table = pd.DataFrame(
        {
            "return": np.arange(20, dtype=np.int64),
            "truncated": [False] * 17 + [True] * 3,
            "epsilon": np.linspace(1.0, 0.05, 20),
            "loss": np.nan,
        }
    )
    curve = cli.learning_curve(table)
    assert curve["episodes"].tolist()[:2] == ["1-2", "3-4"] and len(curve) == 10
    assert curve["mean return"].tolist() == [0.5 + 2 * k for k in range(10)]
    assert curve["full"].tolist() == [0.0] * 8 + [0.5, 1.0]
    assert curve["epsilon"].iloc[-1] == pytest.approx(0.05) and curve["loss"].isna().all()
    text = cli.format_curve(curve).splitlines()
    assert text[0].split() == ["episodes", "mean", "return", "full", "epsilon", "loss"]
    assert text[-1].split() == ["19-20", "18.5", "1.00", "0.05", "-"]


@pytest.mark.parametrize(
    "body, match",
    [
        (
            TINY + "episode: 5\n",
            r"bad.yaml: unknown settings key\(s\) 'episode'; allowed: kind, agent, scenario",
        ),
        (TINY.replace("seed: 2\n", ""), r"missing settings key\(s\) 'seed'"),
        (TINY.replace("alpha: 0.7", "alpha: 1.5"), r"agent field 'alpha' is 1.5; allowed"),
        (TINY.replace("alpha: 0.7", "alfa: 0.7"), r"unknown dqn field\(s\) 'alfa'"),
        (
            TINY.replace("kind: dqn", "kind: ppo"),
            r"bad.yaml: settings key 'kind' is 'ppo'; allowed: one of qlearning, dqn$",
        ),
        (TINY.replace("scenario: learnable", "scenario: mars"), r"unknown scenario 'mars'"),
        (TINY.replace("scenario: learnable", "scenario: [1]"), r"'scenario' is \[1\]"),
        (TINY.replace("max_iterations: 50", "max_iterations: 0"), r"'max_iterations' is 0"),
        (
            TINY.replace("max_iterations: 50", "gravity: 3"),
            r"unknown scenario field\(s\) 'gravity'",
        ),
        (
            TINY.replace("episodes: 5", "episodes: 0"),
            r"'episodes' is 0; allowed: an integer in \[1, 2147483647\]",
        ),
        (TINY.replace("episodes: 5", "episodes: five"), r"'episodes' is 'five'"),
        (TINY.replace("seed: 2", "seed: -1"), r"'seed' is -1"),
        (TINY.replace("agent: {", "agent: [").replace("0.7}", "0.7]"), r"'agent' is \["),
        (TINY.replace("overrides: {max_iterations: 50}", "overrides: 3"), r"'overrides' is 3"),
        ("- kind: dqn\n", r"'\(the file\)' is \[\{'kind': 'dqn'\}\]; allowed: a mapping"),
        ("kind: [dqn\n", r"is not YAML"),
        ("!!python/object/apply:os.system ['echo no']\n", r"is not YAML"),
    ],
)
def test_bad_settings_are_refused_naming_the_key(tmp_path, body, match):
    f = tmp_path / "bad.yaml"
    f.write_text(body)
    with pytest.raises(cli.SettingsError, match=match):
        cli.read_settings(f, output=tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_an_output_that_is_a_file_or_a_missing_config_is_refused(tmp_path):
    (tmp_path / "tiny.yaml").write_text(TINY)
    (tmp_path / "taken").write_text("")
    with pytest.raises(cli.SettingsError, match="'output' is .*taken'; allowed: a directory"):
        cli.read_settings(tmp_path / "tiny.yaml", output=tmp_path / "taken")
    with pytest.raises(cli.SettingsError, match="'config' is .*nope.yaml'; allowed: a readable"):
        cli.read_settings(tmp_path / "nope.yaml")


def test_a_bad_file_exits_2_with_one_error_line_and_writes_nothing(tmp_path):
    (tmp_path / "bad.yaml").write_text(TINY.replace("alpha: 0.7", "alpha: 1.5"))
    done = _cli("train", "--config", "bad.yaml", cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith("error: ") and "'alpha' is 1.5" in done.stderr
    assert "Traceback" not in done.stderr and not (tmp_path / "build").exists()


@pytest.mark.parametrize(
    "path, setting, alpha",
    [
        ("configs/qlearning.yaml", settings.FIG4_QLEARNING, 0.8),
        ("configs/dqn_2x40.yaml", settings.DQN_RUN2, 0.7),
        ("configs/dqn_2x20.yaml", settings.DQN_RUN1, 0.65),
    ],
)
def test_the_shipped_configs_are_the_papers_runs_in_gazebo(path, setting, alpha):
    s = cli.read_settings(REPO / path)
    (paper,) = experiments.specs(setting.but(alphas=(alpha,)), "gazebo", [0], 1500, 2000)
    assert s.spec.key == paper.key and s.spec.scenario_name == "gazebo"


def test_agents_and_rollout_commands_read_the_shipped_agents(tmp_path):
    spec = RunSpec.make("qlearning", "learnable", 20, 0, {"max_iterations": 60}, alpha=0.7)
    runs, root = tmp_path / "runs", tmp_path / "trained"
    sweep.run_sweep([spec], executor="local", workers=1, progress=False, root=runs)
    save_trained("qlearning-a0.7", spec, root=root, runs=runs)
    done = _cli("agents", "--root", str(root), cwd=tmp_path)
    assert done.stdout == (
        "qlearning-a0.7: qlearning in learnable[max_iterations=60], 20 episodes, seeds 0\n"
    )
    done = _cli("rollout", "qlearning-a0.7", "--root", str(root), "--episodes", "2", cwd=tmp_path)
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and len(lines) == 2
    assert lines[0].startswith("Q-learning (alpha 0.7) seed 0 in learnable, tilt seed 0: held ")
    assert lines[1].endswith(" of 60 iterations")
    done = _cli("rollout", "dqn-2x40", "--root", str(root), cwd=tmp_path)
    assert done.returncode == 2 and "'name' is 'dqn-2x40'; allowed: qlearning-a0.7" in done.stderr
