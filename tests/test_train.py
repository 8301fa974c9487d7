"""The one training loop: tables, seeding, divergence, bad input, saved state."""

import hashlib
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from replication import env, train
from replication.agents import ConfigError
from replication.world import scenarios

SMALL = dict(scenario="learnable", episodes=30)


def table_digest(table: pd.DataFrame) -> str:
    return hashlib.sha256(
        pd.util.hash_pandas_object(table.drop(columns="wall_time_s"), index=True).values.tobytes()
    ).hexdigest()


@pytest.mark.parametrize("kind", ["qlearning", "dqn"])
def test_same_seed_identical_table_different_seed_differs(kind):
    a = train.train(kind, seed=3, **SMALL)
    b = train.train(kind, seed=3, **SMALL)
    c = train.train(kind, seed=4, **SMALL)
    cols = [k for k in train.COLUMNS if k != "wall_time_s"]
    pd.testing.assert_frame_equal(a.table[cols], b.table[cols])
    assert not a.table[cols].equals(c.table[cols])
    assert list(a.table.columns) == list(train.COLUMNS)
    assert len(a.table) == 30


def test_same_seed_identical_in_a_fresh_process():
    here = table_digest(train.train("dqn", seed=5, **SMALL).table)
    code = (
        "import hashlib, pandas as pd\n"
        "from replication import train\n"
        "t = train.train('dqn', scenario='learnable', episodes=30, seed=5).table\n"
        "print(hashlib.sha256(pd.util.hash_pandas_object(t.drop(columns='wall_time_s'),"
        " index=True).values.tobytes()).hexdigest())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == here


def test_returns_are_balanced_iterations():
    sc = scenarios.get("learnable", max_iterations=40)
    t = train.train("qlearning", scenario=sc, episodes=60, seed=0).table
    ended, full = t[t.terminated], t[t.truncated]
    assert len(ended) and len(full)  # both kinds of episode end occur
    assert (ended["return"] == ended["length"] - 1).all()
    assert (full["return"] == 40).all() and (full["length"] == 40).all()
    assert (t.terminated ^ t.truncated).all()
    assert (t["epsilon"].diff().dropna() <= 0).all()  # the authors' schedule only shrinks


def test_paper_rule_diverges_and_is_recorded_not_raised():
    r = train.train("qlearning", scenario="learnable", episodes=1500, seed=0, update_rule="paper")
    assert r.diverged_at is not None
    assert len(r.table) == r.diverged_at + 1
    assert r.table["diverged"].iloc[-1] and r.table["diverged"].sum() == 1


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(agent="qlearning", alpha=0.0), "alpha"),
        (dict(agent="qlearning", alpha=1.2), "alpha"),
        (dict(agent="dqn", gamma=1.5), "gamma"),
        (dict(agent="qlearning", episodes=0), "episodes"),
        (dict(agent="sarsa"), "sarsa"),
        (dict(agent="qlearning", update_rule="double"), "update_rule"),
    ],
)
def test_bad_input_fails_before_any_simulation(monkeypatch, kwargs, field):
    def boom(*a, **k):
        raise AssertionError("simulated before validating")

    monkeypatch.setattr(env, "load", boom)
    with pytest.raises(ConfigError, match=field):
        train.train(**kwargs)


def test_state_round_trips_through_safe_formats(tmp_path):
    q = train.train("qlearning", seed=1, **SMALL)
    q.save(tmp_path / "q")
    st = train.load_state(tmp_path / "q" / "state.npz")
    np.testing.assert_array_equal(st["q"], q.state["q"])
    d = train.train("dqn", seed=1, **SMALL)
    d.save(tmp_path / "d")
    sd = train.load_state(tmp_path / "d" / "state.pt")
    assert set(sd) == set(d.state)
    back = pd.read_parquet(tmp_path / "d" / "episodes.parquet")
    pd.testing.assert_frame_equal(back, d.table)


def test_greedy_policies_have_the_controllers_call_shape():
    for kind in ("qlearning", "dqn"):
        pol = train.train(kind, seed=0, **SMALL).policy()
        e = env.load("learnable", seed=0)
        e.reset_reading()
        pol.reset()
        v = pol(e)
        assert v in (-200.0, -100.0, -50.0, -25.0, -10.0, 10.0, 25.0, 50.0, 100.0, 200.0)
        assert pol.q_values(e).shape == (10,)


@pytest.mark.parametrize(
    "kind, fields", [("qlearning", {}), ("dqn", {"hidden": (8, 8), "prefill": 50})]
)
def test_a_short_run_is_the_prefix_of_the_long_run_of_its_seed(kind, fields):
    """Nothing in a run depends on how many episodes follow (exploration decays per
    episode, the generators are drawn in order): the 12-episode run is the first 12
    episodes of the 30-episode run, bit for bit (the 200- and 1500-episode runs, small)."""
    sc = scenarios.get("gazebo", max_iterations=300)
    short = train.train(kind, sc, 12, 3, **fields).table.drop(columns="wall_time_s")
    long = train.train(kind, sc, 30, 3, **fields).table.drop(columns="wall_time_s")
    assert len(long) == 30 and long["length"].iloc[12:].sum() > 0
    pd.testing.assert_frame_equal(short, long.iloc[:12].reset_index(drop=True), check_exact=True)
