"""The match to the authors' output: the stated rule, and the table it fills."""

import math

import numpy as np
import pandas as pd

from replication import evidence
from replication.paper import match


def test_match_rule_by_hand():
    assert match.match_verdict(10.0, [8.0, 9.0, 9.5]) == "matches"  # 10 <= 9.5 + 15 % of 10
    assert match.match_verdict(12.0, [8.0, 9.0, 9.5]) == "differs"
    assert match.match_verdict(7.0, [8.0, 9.0, 9.5]) == "matches"  # 7 >= 8 - 1.05
    assert match.match_verdict(10.0, [8.0, 9.0]) == "inconclusive"  # 2 seeds
    assert match.match_verdict(10.0, [8.0, 9.0, math.nan]) == "inconclusive"
    assert match.match_verdict(math.inf, [5.0, math.inf, 7.0]) == "matches"
    assert match.match_verdict(17.0, [math.inf] * 3) == "differs"  # never learns
    # one seed learns at 9, two never: 17 lies in the range [9, never]
    assert match.match_verdict(17.0, [9.0, math.inf, math.inf]) == "matches"
    assert match.match_verdict(17.0, [30.0, 40.0, math.inf]) == "differs"  # 17 < 30 - 2.55


def test_match_table_puts_every_fingerprint_beside_the_authors_value():
    authors = evidence.authors_fingerprints()
    rows = []
    for seed in range(3):
        rows.append({"variant": "same", "seed": seed, **authors})
        rows.append({"variant": "off", "seed": seed, **{k: 10 * v for k, v in authors.items()}})
    table = match.match_table(pd.DataFrame(rows))
    assert set(table["fingerprint"]) == set(match.FINGERPRINTS)
    assert len(table) == 2 * len(match.FINGERPRINTS)
    same = table[table["variant"] == "same"]
    assert (same["verdict"] == "matches").all()
    np.testing.assert_allclose(same["mean"], same["authors"])
    off = table[table["variant"] == "off"]
    assert (off["verdict"] == "differs").all()
    counts = match.match_counts(table)
    assert counts.loc["same", "matches"] == len(match.FINGERPRINTS)
    assert counts.loc["off", "differs"] == len(match.FINGERPRINTS)


def test_fingerprint_values_of_a_variant_with_its_dqn_log():
    lengths = {0: np.array([28, 1, 63, 1] + [2000] * 96), 1: np.array([50] * 100)}
    v = match.fingerprint_values("gz", "gazebo", {}, [0, 1], lengths)
    assert list(v.columns) == ["variant", "seed", *match.FINGERPRINTS]
    assert v.loc[0, "first_full_real"] == 3 and v.loc[1, "first_full_real"] == math.inf
    assert v["quantum"].between(4.2e-4, 4.5e-4).all()
