"""The learners' C episode loops (replication/kernel.c) against the Python loops: the same
numbers, bit for bit, in every kind of world they run; and the build's faults."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from replication import env, kernel, scenarios, train
from replication.agents import STANDARD_DQN, make_config

pytestmark = pytest.mark.skipif(kernel.get() is None, reason="no C compiler here")

COLS = [c for c in train.COLUMNS if c != "wall_time_s"]
LEARNERS = {
    "qlearning": make_config("qlearning", alpha=0.8),
    "dqn authors": make_config("dqn", hidden=(20, 20), gamma=0.9, alpha=0.7),
    "dqn standard": make_config("dqn", hidden=(20, 20), alpha=0.7, **STANDARD_DQN),
}
# A world of each kind the kernel runs: true pitch, the quaternion reading, the Gazebo
# world (velocity reset, drawn steps per iteration, stale readings, surviving targets),
# and a Gazebo world with a command hold and fixed iterations.
WORLDS = {
    "learnable": scenarios.get("learnable", max_iterations=300),
    "original-code": scenarios.get("original-code", max_iterations=300),
    "gazebo": scenarios.get("gazebo", max_iterations=300),
    "gazebo fixed steps, held": scenarios.get(
        "gazebo", max_iterations=300, steps_per_iteration=(), command_hold=0.1
    ),
}


def both(cfg, sc, episodes=25, seeds=(0, 3)):
    runs = [train.Run(cfg, sc, episodes, s) for s in seeds]
    with kernel.disabled():
        python = train.run_batch(runs)
    return python, train.run_batch(runs)


@pytest.mark.parametrize("world", list(WORLDS))
@pytest.mark.parametrize("learner", list(LEARNERS))
def test_the_c_loops_give_the_python_loops_numbers_bit_for_bit(learner, world):
    sc = WORLDS[world]
    e = env.load(sc, seed=0)
    assert kernel.applies(e)
    python, c = both(LEARNERS[learner], sc)
    for a, b in zip(python, c, strict=True):
        pd.testing.assert_frame_equal(a.table[COLS], b.table[COLS])
        assert a.physics_steps == b.physics_steps
        for k in a.state:
            x, y = a.state[k], b.state[k]
            same = torch.equal(x, y) if isinstance(x, torch.Tensor) else np.array_equal(x, y)
            assert same, k
    lengths = python[0].table["length"]
    assert lengths.max() > 64  # the runs crossed chunk boundaries of the random draws


def test_episodes_that_reach_the_cap_end_as_truncated_in_both_loops():
    sc = scenarios.get("gazebo", max_iterations=40)  # the robot stays up for 40
    python, c = both(LEARNERS["qlearning"], sc, episodes=6, seeds=(1,))
    assert c[0].table["truncated"].any()
    pd.testing.assert_frame_equal(python[0].table[COLS], c[0].table[COLS])


def test_the_kernel_stands_aside_where_it_cannot_run_an_iteration():
    assert not kernel.applies(env.load("paper", seed=0))  # a hold on simulated time
    e = env.load("learnable", seed=0)
    wrapped = e.advance
    e.advance = lambda v: wrapped(v)  # a wrapper (a recorder) must see every iteration
    assert not kernel.applies(e)
    with kernel.disabled():
        assert not kernel.applies(env.load("learnable", seed=0))
    assert kernel.applies(env.load("learnable", seed=0))


def test_the_kernel_steps_the_bindings_own_libmujoco():
    kernel.get()
    maps = Path("/proc/self/maps").read_text().splitlines()
    libs = {line.split()[-1] for line in maps if "libmujoco" in line}
    assert len(libs) == 1  # one copy: the models and the steps share their library


def test_a_failing_compiler_is_a_clear_error_and_leaves_no_file(tmp_path):
    bad = tmp_path / "cc"
    bad.write_text("#!/bin/sh\necho 'cc: error: no space left on device' >&2\nexit 1\n")
    bad.chmod(0o755)
    with pytest.raises(OSError, match="no space left on device"):
        kernel.build(tmp_path / "cache", compiler=str(bad))
    assert list((tmp_path / "cache").iterdir()) == []


def test_without_a_compiler_the_python_loops_run_and_say_so(tmp_path):
    code = (
        "import warnings, replication.kernel as k\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    assert k.get() is None\n"
        "print(w[0].message)\n"
    )
    environ = {**os.environ, "PATH": str(tmp_path), "REPLICATION_CACHE": str(tmp_path / "c")}
    environ.pop("CC", None)
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "no C compiler" in out.stdout and "Python loops run" in out.stdout
    # REPLICATION_KERNEL=1 makes it an error instead
    environ["REPLICATION_KERNEL"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True)
    assert out.returncode != 0 and "no C compiler" in out.stderr


def test_two_processes_building_at_once_both_load_a_whole_library(tmp_path):
    code = (
        "import sys, replication.kernel as k\n"
        "from pathlib import Path\n"
        "p = k.build(Path(sys.argv[1]))\n"
        "k.Kernel(p)\n"
        "print(p)\n"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE)
        for _ in range(2)
    ]
    outs = [p.communicate()[0].decode().strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1]
    assert [p.name for p in tmp_path.iterdir()] == [Path(outs[0]).name]  # no temporary left
