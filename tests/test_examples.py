"""examples/ppo_balance.py: a tiny version of the SB3 PPO example runs end to end."""

import importlib.util
import json
from pathlib import Path

import pytest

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
