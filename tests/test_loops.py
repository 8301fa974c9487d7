"""The loops written once (replication.world.loops): compiled and run as Python they give
the same numbers bit for bit; the compiled code calls the bindings' own MuJoCo; its
cache is checked before use, and a bad one is quarantined and rebuilt, never loaded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from replication import env, train
from replication.agents import STANDARD_DQN
from replication.world import jit, loops

COLS = [c for c in train.COLUMNS if c != "wall_time_s"]
LEARNERS = {
    "qlearning": ("qlearning", {"alpha": 0.8}),
    "qlearning, rate bins, Eq. 1": (
        "qlearning",
        {"rate_edges": [-30.0, 0.0, 30.0], "update_rule": "paper"},
    ),
    "dqn authors": ("dqn", {"hidden": [8, 8], "gamma": 0.9, "alpha": 0.7, "prefill": 200}),
    "dqn standard, per-step updates": (
        "dqn",
        {"hidden": [8, 8], "prefill": 200, "batch": 20, "updates_per_step": 1, **STANDARD_DQN},
    ),
}
#: The Gazebo world with its other mechanisms: fixed steps, a hold, a reset with a wait.
GAZEBO_WAIT = {
    "steps_per_iteration": [],
    "command_hold": 0.1,
    "stale_first_reading": None,
    "reset_wait": 0.5,
}

SCRIPT = r"""
import io, json, sys
import numpy as np
from replication import train
from replication.agents import make_config
from replication.world import loops, scenarios
kind, fields, scenario, over = json.loads(sys.argv[1])
runs = [train.Run(make_config(kind, **fields), scenarios.get(scenario, **over), 6, s) for s in (0, 3)]
out = {"mode": loops.MODE, "runs": []}
for r in train.run_batch(runs):
    state = {k: np.asarray(v).tolist() for k, v in r.state.items()}
    out["runs"].append({"table": r.table.drop(columns="wall_time_s").to_json(), "state": state, "steps": r.physics_steps})
print(json.dumps(out))
"""


def _run(args, **environ) -> dict:
    env_vars = {**os.environ, **environ}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(args)],
        capture_output=True,
        text=True,
        env=env_vars,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1]) | {"stderr": proc.stderr}


@pytest.mark.parametrize(
    "learner, scenario, overrides",
    [
        ("qlearning", "learnable", {}),
        ("qlearning, rate bins, Eq. 1", "paper", {}),  # a command hold on simulated time
        ("dqn authors", "gazebo", {}),
        ("qlearning", "gazebo", GAZEBO_WAIT),
        ("dqn standard, per-step updates", "paper", {}),
    ],
)
def test_compiled_and_python_loops_give_the_same_numbers_bit_for_bit(learner, scenario, overrides):
    kind, fields = LEARNERS[learner]
    args = [kind, fields, scenario, {**overrides, "max_iterations": 150}]
    compiled = _run(args)
    python = _run(args, REPLICATION_KERNEL="0")
    assert (compiled["mode"], python["mode"]) == ("compiled", "python")
    assert compiled["runs"] == python["runs"]
    lengths = [json.loads(r["table"])["length"] for r in compiled["runs"]]
    assert sum(sum(x.values()) for x in lengths) > 100  # episodes long enough to mean something


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("scenario", ["paper", "gazebo"])
def test_the_loops_keep_simulated_time_as_mujoco_does(scenario, fast):
    # the command hold of `paper` reads the loops' own clock: it must be mjData.time
    e = env.load(scenario, seed=1, fast=fast, max_iterations=150)
    e.reset()
    for v in np.linspace(-50.0, 50.0, 700):  # across several episodes
        e.step([v])
        assert e.state.world.time == e.physics.data.time


def test_the_compiled_loops_step_the_bindings_own_libmujoco():
    assert loops.MODE == "compiled"
    maps = Path(f"/proc/{os.getpid()}/maps").read_text()
    libs = {line.split()[-1] for line in maps.splitlines() if "libmujoco" in line}
    assert len(libs) == 1, libs


@pytest.mark.parametrize("value", ["off", "no", "false", "2", "yes", ""])
def test_replication_kernel_takes_only_its_stated_values(value):
    proc = subprocess.run(
        [sys.executable, "-c", "import replication.world.loops"],
        capture_output=True,
        text=True,
        env={**os.environ, "REPLICATION_KERNEL": value},
    )
    assert proc.returncode != 0
    assert "REPLICATION_KERNEL" in proc.stderr and "'auto'" in proc.stderr and "'0'" in proc.stderr


def test_an_empty_replication_cache_is_refused():
    proc = subprocess.run(
        [sys.executable, "-c", "import replication.world.loops"],
        capture_output=True,
        text=True,
        env={**os.environ, "REPLICATION_CACHE": ""},
    )
    assert proc.returncode != 0 and "REPLICATION_CACHE" in proc.stderr


def _cache_run(cache: Path, **extra) -> subprocess.CompletedProcess:
    code = (
        "from replication import train;"
        "from replication.world import loops;"
        "r = train.train('qlearning', scenario='gazebo', episodes=3, seed=0);"
        "print(loops.MODE, int(r.table['length'].sum()))"
    )
    environ = {**os.environ, "REPLICATION_CACHE": str(cache), **extra}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environ, timeout=600
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, str]:
    """A cache built once in a fresh directory, and what a run printed with it."""
    cache = tmp_path_factory.mktemp("cache")
    first = _cache_run(cache)
    assert first.returncode == 0, first.stderr
    return cache, first.stdout


def _cache_files(cache: Path) -> list[Path]:
    return sorted(p for p in cache.rglob("*.nbc"))


@pytest.mark.parametrize(
    "damage", ["truncate", "flip", "empty", "symlink", "fifo", "extra", "manifest"]
)
def test_a_damaged_cache_is_quarantined_named_and_rebuilt(built, tmp_path, damage):
    src, expected = built
    cache = tmp_path / "cache"
    subprocess.run(["cp", "-a", str(src), str(cache)], check=True)
    target = _cache_files(cache)[0]
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:500])
    elif damage == "flip":
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "empty":
        target.write_bytes(b"")
    elif damage == "symlink":
        target.unlink()
        target.symlink_to("/dev/zero")
    elif damage == "fifo":
        target.unlink()
        os.mkfifo(target)
    elif damage == "extra":
        (target.parent / "stray.nbc").write_bytes(b"not numba's")
    else:
        (next(cache.glob("loops-*")) / jit.MANIFEST).write_text("{not json")
    got = _cache_run(cache)
    assert got.returncode == 0, got.stderr[-2000:]
    assert got.stdout == expected  # compiled again, the same numbers
    warnings = [line for line in got.stderr.splitlines() if "failed its check" in line]
    assert len(warnings) == 1 and "quarantine" in warnings[0]
    assert list((cache / jit.QUARANTINE).iterdir())  # moved aside, not deleted
    again = _cache_run(cache)  # the rebuilt cache is whole
    assert again.returncode == 0 and "failed its check" not in again.stderr
    assert again.stdout == expected


def test_without_numba_the_loops_run_as_python_and_say_so(tmp_path):
    blocker = tmp_path / "numba"
    blocker.mkdir()
    (blocker / "__init__.py").write_text("raise ImportError('numba is not installed here')")
    got = _cache_run(tmp_path / "cache", PYTHONPATH=str(tmp_path))
    assert got.returncode == 0, got.stderr[-2000:]
    assert got.stdout.startswith("python ") and "run as Python" in got.stderr
    required = _cache_run(tmp_path / "cache", PYTHONPATH=str(tmp_path), REPLICATION_KERNEL="1")
    assert required.returncode != 0 and "numba is not installed here" in required.stderr


def test_two_processes_building_at_once_both_load_a_whole_cache(tmp_path):
    cache = tmp_path / "cache"
    code = (
        "from replication import train;"
        "r = train.train('qlearning', scenario='gazebo', episodes=3, seed=0);"
        "print(int(r.table['length'].sum()))"
    )
    environ = {**os.environ, "REPLICATION_CACHE": str(cache)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=environ,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    assert outs[0][0] == outs[1][0]
    built = list(cache.glob("loops-*"))
    assert len(built) == 1 and jit.problem(built[0]) is None
    assert not [p for p in cache.iterdir() if p.name.startswith(".replication-tmp")]
