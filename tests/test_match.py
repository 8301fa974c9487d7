"""The match to the authors' output: a rule that can fail, on hand-made distributions
(censored ones too), the labels, and the joint judgement of the log."""

import math

import numpy as np
import pandas as pd
import pytest

from replication import evidence
from replication.analysis import stats
from replication.paper import match
from replication.world import scenarios

INF = math.inf


def test_the_rule_is_the_central_95_percent_of_the_seeds_values():
    thirty = list(range(1, 31))
    assert match.match_verdict(15.0, thirty) == "matches"
    assert match.match_verdict(30.0, thirty) == "matches"  # 30 seeds: nothing trimmed
    assert match.match_verdict(31.0, thirty) == "differs"  # no widening
    assert match.match_verdict(0.5, thirty) == "differs"
    eighty = list(range(1, 81))  # two trimmed from each end
    assert stats.central_range(eighty) == (3.0, 78.0)
    assert match.match_verdict(2.0, eighty) == "differs"
    assert match.match_verdict(3.0, eighty) == "matches"
    assert match.match_verdict(15.0, thirty[:29]) == "inconclusive"  # fewer than 30 seeds
    assert match.match_verdict(math.nan, thirty) == "inconclusive"


def test_the_rule_does_not_loosen_as_seeds_are_added():
    rng = np.random.default_rng(0)
    many = rng.normal(0.0, 1.0, 4000)
    assert match.match_verdict(2.5, many) == "differs"  # the central 95 %: about +-1.96
    lo, hi = stats.central_range(many)
    assert -2.1 < lo < -1.8 and 1.8 < hi < 2.1
    # the old rule (the range widened by 15 % of the value) would have said "matches"
    assert many.max() + 0.15 * 2.5 > 2.5


def test_a_value_not_seen_within_the_run_is_censored_not_a_number():
    # 11 of 60 seeds learn within 2-12 real episodes, the others never within the run
    values = [2.0, 3, 4, 4, 5, 6, 8, 9, 10, 12, 12] + [INF] * 49
    assert stats.central_range(values) == (3.0, INF)
    assert match.match_verdict(17.0, values) == "matches"  # marginally: 18 % learn faster
    assert stats.percentile_of(17.0, values) == pytest.approx(100 * 11 / 60)
    assert match.match_verdict(17.0, [INF] * 30) == "differs"  # never learns: 17 is below all
    assert match.match_verdict(1.0, values) == "differs"  # faster than 97.5 % of seeds
    # ties count half
    assert stats.percentile_of(5.0, [5.0] * 30) == 50.0


def test_wilson_intervals_by_hand():
    lo, hi = stats.wilson(11, 60)
    assert lo == pytest.approx(0.1056, abs=1e-3) and hi == pytest.approx(0.2992, abs=1e-3)
    assert stats.wilson(0, 30) == (0.0, pytest.approx(0.1135, abs=1e-3))
    assert all(math.isnan(x) for x in stats.wilson(0, 0))


def test_a_fingerprint_is_in_sample_only_where_the_scenario_was_fitted_to_it():
    gz = scenarios.get("gazebo")
    assert match.in_sample("mean_steps", gz) and match.in_sample("zero_share_first50", gz)
    assert not match.in_sample("quantum", gz)  # 5 N m is the plugin's source, not a fit
    assert not match.in_sample("mean_steps", gz.replace(steps_per_iteration=()))
    assert not match.in_sample("mean_steps", scenarios.get("paper"))


def test_one_seeds_log_is_like_the_authors_within_the_stated_windows():
    a = evidence.authors_fingerprints()
    assert match.like_authors("first_full_real", 20.0, a["first_full_real"])  # within x2 of 17
    assert not match.like_authors("first_full_real", 5.0, a["first_full_real"])
    assert not match.like_authors("first_full_real", INF, a["first_full_real"])  # never
    assert match.like_authors("zero_share_first50", 0.44, a["zero_share_first50"])
    assert not match.like_authors("zero_share_first50", 0.12, a["zero_share_first50"])
    assert match.like_authors("full_share_45_200", 0.93, a["full_share_45_200"])


def test_the_joint_log_match_counts_seeds_like_the_authors_on_every_fingerprint():
    a = evidence.authors_fingerprints()
    like = {k: a[k] for k in match.EARLY_LOG}
    unlike = {**like, "first_full_real": 3.0}  # learns, but far too early
    rows = [
        {"variant": "w", "recipe": "r", "seed": s, **(like if s < 3 else unlike)} for s in range(10)
    ]
    out = match.joint_log_match(pd.DataFrame(rows)).iloc[0]
    assert (out["like"], out["seeds"]) == (3, 10)
    assert out["wilson_lo"] < 0.3 < out["wilson_hi"]
    twice = pd.DataFrame([*rows, rows[0]])  # seed 0's prefix beside its full log
    with pytest.raises(match.MatchError, match="seed 0 twice in w / r"):
        match.joint_log_match(twice)


def test_match_table_labels_verdicts_and_discrimination():
    a = evidence.authors_fingerprints()
    pre, logs = [], []
    for variant, f in (("gazebo", 1.0), ("paper", 10.0)):
        for s in range(30):
            jitter = 1.0 + 0.01 * (s - 15)
            pre.append(
                {
                    "variant": variant,
                    "seed": s,
                    **{
                        k: a[k] * f * jitter
                        for k, fp in match.FINGERPRINTS.items()
                        if fp.source == "prefill"
                    },
                }
            )
            logs.append(
                {
                    "variant": variant,
                    "recipe": "2x40",
                    "seed": s,
                    **{k: a[k] * f * jitter for k in match.LOG_FINGERPRINTS},
                }
            )
    variants = {"gazebo": ("gazebo", {}), "paper": ("paper", {})}
    t = match.match_table(pd.DataFrame(pre), pd.DataFrame(logs), variants)
    g = t[t["variant"] == "gazebo"]
    assert (g["verdict"] == "matches").all()
    assert (t[t["variant"] == "paper"]["verdict"] == "differs").all()
    assert (g["failed_by"] == "paper").all()  # every fingerprint discriminates
    h = match.headline(t, "gazebo")
    assert h["in_sample"] == ["mean_steps", "steps_1", "steps_2", "zero_share_first50"]
    assert (
        h["matched"]
        == h["out_of_sample"]
        == h["matched_discriminating"]
        == len(match.FINGERPRINTS) - 4
    )


def test_bad_match_settings_are_refused_naming_the_field():
    with pytest.raises(match.MatchError, match="draw_seed_count.*at least 30"):
        match.check_seeds(range(29), "draw_seed_count")
    with pytest.raises(match.MatchError, match="quantumm"):
        match.check_names(["quantum", "quantumm"])
    with pytest.raises(match.MatchError, match="quantumm"):
        match.joint_log_match(pd.DataFrame({"variant": [], "recipe": []}), ["quantumm"])
