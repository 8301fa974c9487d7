"""The timing evidence: the authors' random episodes match 1 ms iterations with no hold."""

import numpy as np

from replication import evidence


def test_original_code_random_episodes_match_the_authors_log():
    n = evidence.random_policy_lengths("original-code", episodes=100, seed=0)
    lo, hi = evidence.AUTHORS_RANDOM_EPISODES
    assert lo <= np.median(n) <= hi
    # ...while the plugin's 0.1 s hold or 10 ms iterations make them far shorter.
    held = evidence.random_policy_lengths("original-code", episodes=100, seed=0, command_hold=0.1)
    slow = evidence.random_policy_lengths("original-code", episodes=100, seed=0, control_period=10)
    assert np.median(held) < lo and np.median(slow) < lo


def test_random_lengths_are_reproducible():
    a = evidence.random_policy_lengths("paper", episodes=20, seed=3)
    b = evidence.random_policy_lengths("paper", episodes=20, seed=3)
    assert a.tolist() == b.tolist()
