"""Measurements behind the scenarios' timing choices.

The paper does not say how long one iteration lasted in simulated time. The authors'
DQN log does say how long their first, random-action episodes lasted: 28-215
iterations. :func:`random_policy_lengths` measures the same thing here for any scenario
and override, so the evidence for a timing choice is one call away::

    >>> from replication import evidence
    >>> evidence.timing_table()          # scenario x (period, hold) -> length quantiles
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from replication import env as env_mod
from replication.env import PAPER_ACTIONS

#: The random early episodes of the authors' DQN log (``SelfBalanceDeepRLQ.ipynb``).
AUTHORS_RANDOM_EPISODES = (28, 215)


def random_policy_lengths(
    scenario: str = "original-code", episodes: int = 200, seed: int = 0, **overrides
) -> np.ndarray:
    """Episode lengths of a uniformly random choice among the paper's 10 actions."""
    e = env_mod.load(scenario, seed=seed, **overrides)
    rng = np.random.default_rng(seed)
    lengths = np.empty(episodes, dtype=np.int64)
    for ep in range(episodes):
        e.reset_reading()
        for a in rng.integers(0, len(PAPER_ACTIONS), e.scenario.max_iterations):
            _, out, trunc = e.advance(PAPER_ACTIONS[a])
            if out or trunc:
                break
        lengths[ep] = e.iteration
    return lengths


def timing_table(
    scenarios=("paper", "original-code"),
    periods=(1, 10),
    holds=(0.0, 0.1),
    episodes: int = 200,
    seed: int = 0,
) -> pd.DataFrame:
    """Random-policy episode-length quantiles per scenario, control period and hold."""
    rows = []
    for sc in scenarios:
        for period in periods:
            for hold in holds:
                n = random_policy_lengths(
                    sc, episodes, seed, control_period=period, command_hold=hold
                )
                q5, q50, q95 = np.percentile(n, [5, 50, 95])
                lo, hi = AUTHORS_RANDOM_EPISODES
                rows.append(
                    dict(
                        scenario=sc,
                        control_period=period,
                        iteration_ms=period * env_mod.get(sc).physics_dt * 1e3,
                        command_hold_s=hold,
                        p5=q5,
                        median=q50,
                        p95=q95,
                        max=int(n.max()),
                        median_in_authors_range=bool(lo <= q50 <= hi),
                    )
                )
    return pd.DataFrame(rows)
