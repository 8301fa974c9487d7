"""Every scenario on the compiled loops, with the numbers of the Python loops they replaced:
the command hold on simulated time (`paper`) and per-step DQN updates, which the old C
loops left to Python, against the tables and states the Python loops of commit 1a63a04
computed (``tests/data/python_loops_1a63a04.json``, written by running this file's cases
at that commit; the DQN with the pre-fill of that time, ``prefill_mode="reset"``)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from replication import train
from replication.agents import make_config
from replication.world import scenarios

GOLDEN = json.loads((Path(__file__).parent / "data" / "python_loops_1a63a04.json").read_text())
CASES = {
    "qlearning, paper (a command hold on simulated time)": (
        "qlearning",
        {"alpha": 0.7},
        "paper",
        40,
        0,
    ),
    "qlearning, paper, rate bins and Eq. (1)": (
        "qlearning",
        {"rate_edges": (-30.0, 0.0, 30.0), "update_rule": "paper"},
        "paper",
        40,
        1,
    ),
    "dqn, learnable, per-step updates": (
        "dqn",
        {
            "hidden": (8, 8),
            "prefill": 200,
            "batch": 20,
            "updates_per_step": 1,
            "prefill_mode": "reset",
        },
        "learnable",
        8,
        2,
    ),
    "dqn, paper, per-step updates": (
        "dqn",
        {
            "hidden": (8, 8),
            "prefill": 200,
            "batch": 20,
            "updates_per_step": 1,
            "target_rule": "standard",
            "loss": "huber",
            "target_update": 2,
            "prefill_mode": "reset",
        },
        "paper",
        8,
        3,
    ),
}


def _digest(state: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        v = state[k]
        h.update(k.encode())
        h.update(np.ascontiguousarray(v.numpy() if hasattr(v, "numpy") else v).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("name", list(CASES))
def test_the_compiled_loops_give_the_old_python_loops_numbers(name):
    kind, fields, sc, episodes, seed = CASES[name]
    r = train.run(
        make_config(kind, **fields), scenarios.get(sc, max_iterations=400), episodes, seed
    )
    want = GOLDEN[name]
    assert r.table["length"].tolist() == want["lengths"]
    assert r.table["epsilon"].tolist() == want["epsilon"]
    assert r.physics_steps == want["physics_steps"]
    assert _digest(r.state) == want["state_sha256"]
