"""The committed copy of the authors' printed output, and its parsed forms."""

import hashlib
import re

import numpy as np
import pytest

from replication import authors


@pytest.mark.parametrize("name", sorted(authors.SOURCE["files"]))
def test_committed_outputs_are_the_ones_source_json_names(name):
    text = (authors.ASSETS / name).read_text()
    meta = authors.SOURCE["files"][name]
    assert hashlib.sha256(text.encode()).hexdigest() == meta["sha256"]
    assert len(text) == meta["characters"]
    assert authors.SOURCE["commit"] == "dd9304f7a80abacc813948eec47a55846dd03aed"
    assert authors.SOURCE["notebook"] == "Notebook/SelfBalanceDeepRLQ.ipynb"


def test_prefill_has_the_thousand_transitions_of_one_unbroken_walk():
    p = authors.prefill()
    assert len(p) == 1000
    assert (p["reward"] == 1).all()  # never out of the (scaled) limit: the scaling bug
    # each stored next state is the following transition's state: no reset in between
    np.testing.assert_array_equal(p["s_next"].to_numpy()[:-1], p["s"].to_numpy()[1:])
    assert set(p["action"]) == {-200, -100, -50, -25, -10, 10, 25, 50, 100, 200}
    # only the first state is scaled (read before the loop); the rest are raw q_y
    assert p.loc[0, "s"] == pytest.approx(0.0807146917870581)
    assert p.loc[0, "qy"] == pytest.approx(0.0807146917870581 * 3.14 / 180.0)
    assert np.abs(p["qy_next"]).max() < 0.2


def test_prefill_true_pitch_range_is_the_reference_figure():
    qy = authors.prefill()["qy_next"].to_numpy()
    true_deg = np.degrees(2.0 * np.arcsin(qy))
    assert true_deg.min() == pytest.approx(-19.27, abs=0.01)
    assert true_deg.max() == pytest.approx(21.89, abs=0.01)


def test_episode_log_rows_equal_the_printed_lines():
    lines = [
        line.strip()
        for line in (authors.ASSETS / "episode_log.txt").read_text().splitlines()
        if line.strip()
    ]
    log = authors.episode_log()
    printed = log[log["status"] != "zero"]
    assert len(lines) == len(printed) == 1474
    for line, row in zip(lines, printed.itertuples(), strict=True):
        m = re.match(r"Episode (\d+) (Failed|Passed)! Reward (\d+)", line)
        assert (int(m[1]), m[2].lower(), int(m[3])) == (row.episode, row.status, row.reward)


def test_episode_log_zero_reward_episodes_are_the_unprinted_ones():
    log = authors.episode_log()
    assert len(log) == 1500
    zero = log.loc[log["status"] == "zero", "episode"].tolist()
    assert zero[:11] == list(range(1, 22, 2))  # every other early episode
    assert len(zero) == 26
    assert (log.loc[log["status"] == "zero", "length"] == 1).all()
    first_full = int(log.loc[log["full"], "episode"].iloc[0])
    assert first_full == 31  # "first full 2000-step episode at 31"
    assert log.loc[log["status"] == "failed", "length"].tolist()[:12] == [
        28,
        63,
        66,
        139,
        86,
        136,
        215,
        68,
        184,
        181,
        110,
        134,
    ]
