"""examples/ppo_balance.py: a tiny version of the SB3 PPO example runs end to end."""

import importlib.util
import json
from pathlib import Path

import pandas as pd
import pytest

from replication import env, rollout, train
from replication.world import scenarios

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "ppo_balance.py"


@pytest.fixture(scope="module")
def ppo_balance():
    spec = importlib.util.spec_from_file_location("ppo_balance", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tiny_ppo_run_trains_and_evaluates(ppo_balance):
    record = ppo_balance.run(0, steps=128, episodes=2, iterations=30, n_steps=64, batch_size=32)
    lengths = record["greedy_lengths"]
    assert len(lengths) == 2 and all(0 <= n <= 30 for n in lengths)
    assert record["full_length"] == sum(n == 30 for n in lengths)
    assert record["scenario"] == "learnable" and record["pitch_rate"] and record["normalize"]


def test_tiny_ppo_command_line_writes_one_record_per_seed(ppo_balance, tmp_path, capsys):
    out = tmp_path / "ppo.json"
    argv = ["--seeds", "0", "1", "--steps", "64", "--n-steps", "32", "--episodes", "1"]
    assert ppo_balance.main([*argv, "--iterations", "20", "--raw", "--json", str(out)]) == 0
    records = json.loads(out.read_text())
    assert [r["seed"] for r in records] == [0, 1]
    assert all(not r["normalize"] and len(r["greedy_lengths"]) == 1 for r in records)
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 2 and printed[0].startswith("seed 0: greedy episode lengths [")


PEERS = EXAMPLE.with_name("peers.py")


def test_tiny_peer_comparison_writes_one_record_per_learner_and_seed(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("peers", PEERS)
    peers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peers)
    argv = ["--seeds", "0", "--steps", "64", "--dqn-episodes", "4", "--episodes", "2"]
    assert peers.main([*argv, "--iterations", "20", "--out", str(tmp_path)]) == 0
    body = json.loads((tmp_path / "learnable.json").read_text())
    records = {r["learner"]: r for r in body["records"]}
    assert list(records) == list(peers.LEARNERS) and body["learners"].keys() == records.keys()
    for r in records.values():
        assert len(r["greedy_lengths"]) == 2 and all(0 <= n <= 20 for n in r["greedy_lengths"])
        assert r["full"] == sum(n == 20 for n in r["greedy_lengths"])
    # the authors' DQN: its pre-fill (1000 steps) alone passes the 64-step budget, so the
    # budget run is its first episode; SB3 trains at least the budget
    assert records["authors-dqn-budget"]["train_episodes"] == 1
    assert records["authors-dqn"]["train_episodes"] == 4
    assert all(records[n]["train_steps"] >= 64 for n in peers.SB3)
    csv = pd.read_csv(tmp_path / "learnable.csv")
    assert len(csv) == 2 * len(peers.LEARNERS) and set(csv["tilt_seed"]) == {10_000, 10_001}
    table = (tmp_path / "learnable.md").read_text().splitlines()
    assert len(table) == 2 + len(peers.LEARNERS) and table[2].startswith("| authors-dqn |")
    assert len(capsys.readouterr().out.splitlines()) == len(peers.LEARNERS) + len(table)


def test_peer_greedy_episodes_through_the_adapter_are_the_rollouts(tmp_path):
    """A greedy policy of the package (here a Q table), evaluated through the Gymnasium
    adapter as SB3's learners are, holds as long as :func:`replication.rollout.rollout`
    says from the same tilts."""
    spec = importlib.util.spec_from_file_location("peers", PEERS)
    peers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peers)
    sc = scenarios.get("learnable", max_iterations=300)
    policy = train.train("qlearning", sc, 5, 0).policy()
    through = peers.greedy_lengths(
        peers.policy_action(policy), peers.make_env("learnable", 300, False, False), 3
    )
    direct = [
        int(rollout.rollout(env.load(sc), policy, seed=peers.EVAL_SEED + k)["reward"].sum())
        for k in range(3)
    ]
    assert through == direct and len(set(direct)) > 1
