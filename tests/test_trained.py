"""Trained agents that ship: saved from the run store, loaded as the live agent, refused
when missing or changed."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest

from replication import agents, env, files, rollout, train
from replication.learners import trained
from replication.learners.trained import TrainedAgentError, load_trained
from replication.runs import store, sweep
from replication.runs.spec import RunSpec
from replication.runs.trained import save_trained
from replication.validation import ReplicationError, SweepError

#: Tiny runs: Q-learning learns a little in 40 episodes of at most 300 iterations; the
#: DQN's 8 x 8 network trains 6 episodes (one minibatch each).
RUNS = {
    "qlearning-a0.7": RunSpec.make(
        "qlearning", "learnable", 40, 3, {"max_iterations": 300}, alpha=0.7
    ),
    "dqn-8x8": RunSpec.make(
        "dqn", "learnable", 6, 3, {"max_iterations": 300}, hidden=(8, 8), gamma=0.9, alpha=0.7
    ),
}


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """(trained root, runs root): both tiny runs computed by the sweep, then saved."""
    base = tmp_path_factory.mktemp("trained")
    runs, root = base / "runs", base / "trained"
    sweep.run_sweep(list(RUNS.values()), executor="local", workers=1, progress=False, root=runs)
    for name, spec in RUNS.items():
        save_trained(name, spec, root=root, runs=runs)
    return root, runs


def _comparable(table: pd.DataFrame) -> pd.DataFrame:
    """A rollout table with its logged Q values as one float matrix per row, comparable."""
    t = table.copy()
    t["q_values"] = [tuple(np.asarray(q).tolist()) for q in t["q_values"]]
    return t


@pytest.mark.parametrize("name", sorted(RUNS))
def test_the_loaded_agents_greedy_rollout_is_the_live_agents_bit_for_bit(shipped, name):
    root, _ = shipped
    spec = RUNS[name]
    live = train.run(spec.agent, spec.scenario, spec.episodes, spec.seed).policy()
    loaded = load_trained(name, seed=3, root=root)
    assert type(loaded) is type(live)
    a = rollout.rollout(env.load(spec.scenario), loaded, seed=11)
    b = rollout.rollout(env.load(spec.scenario), live, seed=11)
    assert len(a) > 5
    pd.testing.assert_frame_equal(_comparable(a), _comparable(b), check_exact=True)
    if spec.kind == "qlearning":  # the trained policy table, not a fresh arg-max of Q
        assert loaded.pi is not None and np.array_equal(loaded.pi, live.pi)
        assert np.array_equal(loaded.q, live.q)


def test_the_state_is_the_stores_bytes_and_config_json_says_what_it_is(shipped):
    root, runs = shipped
    spec = RUNS["dqn-8x8"]
    d = trained.agent_dir("dqn-8x8", 3, root)
    assert sorted(p.name for p in d.iterdir()) == ["config.json", "state.pt"]
    data = (d / "state.pt").read_bytes()
    assert data == (store.run_dir(spec, runs) / "state.pt").read_bytes()
    c = json.loads((d / "config.json").read_text())
    assert c["sha256"] == hashlib.sha256(data).hexdigest() and c["size"] == len(data)
    assert (c["kind"], c["scenario"], c["overrides"]) == (
        "dqn",
        "learnable",
        {"max_iterations": 300},
    )
    assert (c["episodes"], c["seed"], c["run_key"], c["state_file"]) == (6, 3, spec.key, "state.pt")
    assert trained.agent_config("dqn", c["agent"]) == spec.agent
    q = trained.trained_config("qlearning-a0.7", 3, root)
    assert q["state_file"] == "state.npz" and q["agent"]["alpha"] == 0.7
    assert trained.names(root) == ["dqn-8x8", "qlearning-a0.7"] and trained.seeds(
        "dqn-8x8", root
    ) == [3]


def test_agents_re_exports_the_loader():
    assert agents.load_trained is load_trained


def test_a_name_or_seed_that_is_not_there_is_refused_naming_what_is(shipped):
    root, _ = shipped
    with pytest.raises(
        TrainedAgentError, match=r"'name' is 'dqn-2x99'; allowed: dqn-8x8, qlearning-a0.7"
    ):
        load_trained("dqn-2x99", root=root)
    with pytest.raises(TrainedAgentError, match=r"dqn-8x8: .*'seed' is 0; allowed: 3$"):
        load_trained("dqn-8x8", seed=0, root=root)
    with pytest.raises(TrainedAgentError, match="'seed' is True"):
        load_trained("dqn-8x8", seed=True, root=root)
    with pytest.raises(TrainedAgentError, match="'name' is '../trained/dqn-8x8'"):
        load_trained("../trained/dqn-8x8", seed=3, root=root)
    assert issubclass(TrainedAgentError, ReplicationError)


def test_an_empty_directory_says_it_holds_no_agents(tmp_path):
    with pytest.raises(TrainedAgentError, match="allowed: none .* holds no agents"):
        load_trained("dqn-2x40", root=tmp_path)


@pytest.mark.parametrize("name", sorted(RUNS))
def test_a_changed_state_file_is_refused(shipped, tmp_path, name):
    root, runs = shipped
    save_trained(name, RUNS[name], root=tmp_path, runs=runs)
    f = next(
        p for p in trained.agent_dir(name, 3, tmp_path).iterdir() if p.name.startswith("state")
    )
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0x01
    f.write_bytes(bytes(data))
    with pytest.raises(TrainedAgentError, match="does not match the SHA-256"):
        load_trained(name, seed=3, root=tmp_path)


def test_saving_again_replaces_the_directory_and_leaves_no_temporaries(shipped, tmp_path):
    _, runs = shipped
    spec = RUNS["qlearning-a0.7"]
    d = save_trained("q", spec, root=tmp_path, runs=runs)
    (d / "stray.txt").write_text("from before")
    assert save_trained("q", spec, root=tmp_path, runs=runs) == d
    assert sorted(p.name for p in d.iterdir()) == ["config.json", "state.npz"]
    assert not [p for p in tmp_path.rglob("*") if files.parse_temp(p.name)]


def test_saving_a_run_that_is_not_stored_or_a_bad_name_is_refused(shipped, tmp_path):
    _, runs = shipped
    missing = RunSpec.make("qlearning", "learnable", 7, 3, {"max_iterations": 300})
    with pytest.raises(SweepError, match="is not in"):
        save_trained("q", missing, root=tmp_path, runs=runs)
    with pytest.raises(TrainedAgentError, match=r"'name' is '\.\./q'"):
        save_trained("../q", RUNS["qlearning-a0.7"], root=tmp_path, runs=runs)
    assert not list(tmp_path.iterdir())
