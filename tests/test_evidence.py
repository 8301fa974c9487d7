"""The evidence: random-policy timing, and the fingerprints of the authors' own output."""

import math

import numpy as np
import pytest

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


# --- fingerprints, on hand-made traces ------------------------------------------------------
def _quantised_trace(q=3e-4, n=600, seed=0, noise=0.02):
    rng = np.random.default_rng(seed)
    steps = rng.choice([0, 1, 2, 3], size=n, p=[0.02, 0.35, 0.55, 0.08])
    sign = np.repeat(rng.choice([-1.0, 1.0], size=n // 50 + 1), 50)[:n]
    d = sign * steps * q * (1 + noise * rng.uniform(-1, 1, size=n))
    return d, steps


def test_quantum_recovers_the_step_of_a_quantised_trace_not_half_of_it():
    d, steps = _quantised_trace()
    q, fit = evidence.quantum(d)
    assert q == pytest.approx(3e-4, rel=0.01)
    assert fit > 0.95
    np.testing.assert_array_equal(evidence.steps_per_iteration(d, q), steps)


def test_a_smoothly_growing_trace_has_no_quantum():
    d = np.linspace(1e-5, 2e-3, 500)  # a free fall: each change a bit larger than the last
    _, fit = evidence.quantum(d)
    assert fit < 0.5


def test_step_counts_and_reversal_spacing_by_hand():
    q = 1e-3
    d = np.array([q, 2 * q, -q, -q, 0.0, 3 * q, 2 * q])
    n = evidence.steps_per_iteration(d, q)
    assert n.tolist() == [1, 2, 1, 1, 0, 3, 2]
    assert evidence.step_counts(n).tolist() == [1, 3, 2, 1, 0, 0]
    # reversals at iterations 2 (down) and 5 (up): steps 2,3,4,5 -> cumulative 4 and 8
    assert evidence.reversal_spacing(d, n).tolist() == [4]


def test_true_pitch_range_of_quaternion_y_readings():
    qy = np.sin(np.radians([-10.0, 3.0, 10.0]) / 2)
    assert evidence.true_pitch_range(qy) == pytest.approx(20.0)


def test_log_fingerprints_by_hand():
    lengths = [28, 1, 63, 1, 2000, 1200, 1, 2000] + [2000] * 92
    fp = evidence.log_fingerprints(lengths, early=3)
    assert fp["zero_share_first50"] == pytest.approx(3 / 50)
    assert fp["early_median_length"] == 63  # median of 28, 63, 2000
    assert fp["first_full_real"] == 3  # the third non-zero episode
    assert fp["full_share_from_45"] == 1.0
    assert fp["full_share_last100"] == pytest.approx(94 / 100)
    assert evidence.log_fingerprints([5, 1, 7])["first_full_real"] == math.inf
    # failures followed by a zero-reward episode: 28 -> 1, 63 -> 1, 1200 -> 1; not 2000s
    assert evidence.stale_after_failure(lengths) == (3, 3)


def test_authors_fingerprints_are_the_reference_figures():
    fp = evidence.authors_fingerprints()
    assert fp["quantum"] == pytest.approx(4.34e-4, rel=0.002)
    assert fp["mean_steps"] == pytest.approx(1.7, abs=0.01)
    assert fp["reversal_spacing"] == 198.5  # spacings 297, 98, 401, 100 steps
    assert fp["pitch_range_deg"] == pytest.approx(41.16, abs=0.01)
    assert fp["first_full_real"] == 17  # episode 31, less 14 zero-reward ones before it
    assert fp["zero_share_first50"] == pytest.approx(0.38)


def test_a_scenarios_prefill_fingerprints_are_reproducible_and_tell_worlds_apart():
    gz = evidence.prefill_fingerprints(evidence.simulate_prefill("gazebo", seed=0))
    assert gz == evidence.prefill_fingerprints(evidence.simulate_prefill("gazebo", seed=0))
    assert gz["quantum"] == pytest.approx(4.34e-4, rel=0.02) and gz["quantised"] > 0.9
    assert gz["reversal_spacing"] >= 90  # direction changes only at the 10 Hz updates
    free = evidence.prefill_fingerprints(evidence.simulate_prefill("original-code", seed=0))
    assert free["quantised"] < 0.6 or free["reversal_spacing"] < 20


def test_the_rise_and_the_early_full_share_by_hand():
    cap = 2000
    # zero-reward episodes between; a rise of 700 and 1500 before the first full (real 5)
    log = [100, 1, 120, 700, 1, 1500, 2000] + [2000] * 40 + [50] * 153
    fp = evidence.log_fingerprints(log, cap=cap)
    assert fp["first_full_real"] == 5.0
    assert fp["rise_episodes"] == 2.0  # 700 and 1500; 100 and 120 are not a rise
    assert fp["full_share_45_200"] == pytest.approx(2 / 155)  # episodes 45 and 46 full
    never = evidence.log_fingerprints([300, 900, 1] * 20, cap=cap)
    assert never["first_full_real"] == math.inf  # censored: not seen within the log
    assert never["rise_episodes"] == 15.0  # the 900s among the first 30 real episodes
    assert math.isnan(never["full_share_45_200"])  # a log shorter than 200 episodes
    assert evidence.authors_fingerprints()["rise_episodes"] == 4.0  # 673, 821, 1483, 1610
