"""Measurements behind the scenarios' choices, and the match to the authors' own output.

The paper does not say how long one iteration lasted in simulated time. The authors'
DQN log does say how long their first, random-action episodes lasted: 28-215
iterations. :func:`random_policy_lengths` measures the same thing here for any scenario
and override, so the evidence for a timing choice is one call away::

    >>> from replication import evidence
    >>> evidence.timing_table()          # scenario x (period, hold) -> length quantiles

The authors' printed output (:mod:`replication.authors`) carries the fingerprints of the
world they ran in: whole-step quanta in the pre-fill trace, direction changes only at the
plugin's 10 Hz updates, a bounded random walk, zero-reward episodes after failures.
:func:`prefill_fingerprints` and :func:`log_fingerprints` measure them on any trace or
log and :func:`simulate_prefill` gives a scenario's counterpart of the pre-fill;
:mod:`replication.paper.match` puts a scenario's values beside the authors'::

    >>> evidence.authors_fingerprints()["quantum"]   # 4.34e-4 per physics step
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from replication import authors
from replication import env as env_mod
from replication.env import PAPER_ACTIONS
from replication.world import scenarios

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


# ======================================================================================
# Fingerprints of the authors' world: their printed output beside a scenario's
# ======================================================================================
#: Transitions at the start of a pre-fill trace left out of the step measures: the
#: authors' trace moves by a fraction of a step's quantum until the first 10 Hz update
#: after its start (about transition 53); 100 is past it.
PREFILL_SKIP = 100
#: The pre-fill's length: ``memory_size = 1000`` random-action transitions (cell 15).
PREFILL_ITERATIONS = 1000
#: A transition "is" n physics steps when ``|change| / quantum`` is within this of n.
QUANTUM_TOLERANCE = 0.1
#: The largest whole number of steps one transition is counted as.
MAX_STEPS = 5
#: How many of a log's first non-zero episodes the early-length median uses (the authors'
#: log has 12 before its first episode longer than 600 iterations).
EARLY_EPISODES = 12


def quantum(changes, tolerance: float = QUANTUM_TOLERANCE, max_steps: int = MAX_STEPS):
    """The per-physics-step change ``q`` of a trace of per-iteration changes, and its fit.

    In a world where every physics step moves the reading by the same amount, every
    non-zero ``|change|`` is a whole multiple ``n q`` (``n`` the iteration's physics
    steps). ``q`` is the candidate (a log grid from 1e-6 to 1e-2) under which the largest
    share of the changes are whole multiples ``1 ... max_steps`` within ``tolerance``;
    among candidates that fit as well (within 0.005) the largest wins, since ``q/2`` fits
    the even multiples of ``q`` too. It is then refined as the median of ``|change| / n``
    over the changes that fit.

    Returns:
        ``(q, fit)``: the quantum and the share of non-zero changes that are whole
        multiples of it. A trace without the structure has a low fit: a free pendulum's
        changes grow smoothly.
    """
    d = np.abs(np.asarray(changes, dtype=float))
    d = d[d > 0]
    if d.size == 0:
        return math.nan, math.nan
    grid = np.geomspace(1e-6, 1e-2, 4001)
    ratio = d[None, :] / grid[:, None]
    n = np.rint(ratio)
    ok = (n >= 1) & (n <= max_steps) & (np.abs(ratio - n) < tolerance)
    fit = ok.mean(axis=1)
    i = int(np.flatnonzero(fit >= fit.max() - 0.005)[-1])
    m = ok[i]
    return float(np.median(d[m] / n[i, m])), float(m.mean())


def steps_per_iteration(changes, q: float, max_steps: int = MAX_STEPS) -> np.ndarray:
    """Physics steps of each iteration: ``round(|change| / q)``, capped at ``max_steps``."""
    n = np.rint(np.abs(np.asarray(changes, dtype=float)) / q)
    return np.minimum(n, max_steps).astype(np.int64)


def step_counts(steps, max_steps: int = MAX_STEPS) -> np.ndarray:
    """How many iterations lasted 0, 1, ..., ``max_steps`` physics steps."""
    return np.bincount(np.asarray(steps, dtype=np.int64), minlength=max_steps + 1)


def reversal_spacing(changes, steps) -> np.ndarray:
    """Physics steps between successive reversals of the reading's direction.

    Iterations without change are skipped; the spacing between two reversals is the sum
    of the physics steps of the iterations from one to the next.
    """
    d = np.asarray(changes, dtype=float)
    moving = np.flatnonzero(d != 0)
    sign = np.sign(d[moving])
    at = moving[1:][sign[1:] != sign[:-1]]
    return np.diff(np.cumsum(np.asarray(steps))[at])


def true_pitch_range(qy) -> float:
    """max - min of the true pitch, degrees, of quaternion-y readings (pure pitch)."""
    deg = np.degrees(2.0 * np.arcsin(np.clip(np.asarray(qy, dtype=float), -1.0, 1.0)))
    return float(deg.max() - deg.min())


def prefill_fingerprints(qy) -> dict[str, float]:
    """The fingerprints of a random walk without reset, from its raw quaternion-y readings.

    Args:
        qy: the reading before the first transition, then after each one.

    Returns:
        ``quantum`` (per-step change), ``quantised`` (share of transitions that are whole
        numbers of it), ``mean_steps`` and ``steps_1``/``steps_2`` (share of iterations of
        1 and 2 physics steps), ``reversal_spacing`` (median physics steps between
        reversals of direction), ``reversals_per_1000`` iterations, and
        ``pitch_range_deg`` (true pitch, the whole walk). The step measures leave out the
        first :data:`PREFILL_SKIP` transitions.
    """
    qy = np.asarray(qy, dtype=float)
    d = np.diff(qy)[PREFILL_SKIP:]
    q, fit = quantum(d)
    n = steps_per_iteration(d, q)
    share = step_counts(n) / len(n)
    spacing = reversal_spacing(d, n)
    return {
        "quantum": q,
        "quantised": fit,
        "mean_steps": float(np.mean(n)),
        "steps_1": float(share[1]),
        "steps_2": float(share[2]),
        "reversal_spacing": float(np.median(spacing)) if len(spacing) else math.inf,
        "reversals_per_1000": 1000.0 * (len(spacing) + (len(spacing) > 0)) / len(d),
        "pitch_range_deg": true_pitch_range(qy),
    }


#: A partial episode of a rise: longer than this, shorter than the cap (the authors' log
#: rises through 673, 821, 1483 and 1610 before its first full episode).
RISE_LENGTH = 600
#: The rise is counted among this many first non-zero episodes.
RISE_WINDOW = 30
#: The window of the early full share: episodes 45 to 199, numbered from 0 as printed
#: (from about 45 on nearly every episode of the authors' log is full).
FULL_FROM, FULL_TO = 45, 200


def log_fingerprints(lengths, cap: int = 2000, early: int = EARLY_EPISODES) -> dict[str, float]:
    """Fingerprints of a training log: per episode, in order, the iterations it ran.

    An episode that ended on its first iteration (zero reward: the authors' loop prints
    nothing for it) has length 1.

    Returns:
        ``zero_share_first50`` (share of zero-reward episodes among the first 50),
        ``early_median_length`` (median length of the first ``early`` non-zero episodes:
        the near-random ones, epsilon already below 1 as in the log),
        ``first_full_real`` (the first full episode, counted in non-zero episodes; inf
        -- not seen within the log, a censored value -- if none), ``rise_episodes``
        (partial episodes, longer than :data:`RISE_LENGTH`, before the first full one,
        among the first :data:`RISE_WINDOW` non-zero episodes), ``full_share_45_200``
        (episodes 45 to 199; NaN in a shorter log), ``full_share_from_45`` (45 on) and
        ``full_share_last100``.
    """
    n = np.asarray(lengths, dtype=np.int64)
    zero = n <= 1
    full = n >= cap
    real = n[~zero]
    real_full = np.flatnonzero(real >= cap)
    first = int(real_full[0]) if len(real_full) else RISE_WINDOW
    before = real[: min(first, RISE_WINDOW)]
    return {
        "zero_share_first50": float(zero[:50].mean()),
        "early_median_length": float(np.median(real[:early])) if len(real) else math.nan,
        "first_full_real": float(real_full[0] + 1) if len(real_full) else math.inf,
        "rise_episodes": float(np.sum(before > RISE_LENGTH)),
        "full_share_45_200": float(full[FULL_FROM:FULL_TO].mean())
        if len(n) >= FULL_TO
        else math.nan,
        "full_share_from_45": float(full[45:].mean()) if len(n) > 45 else math.nan,
        "full_share_last100": float(full[-100:].mean()),
    }


def stale_after_failure(lengths, cap: int = 2000) -> tuple[int, int]:
    """(failed episodes followed by a zero-reward one, failed episodes followed by any).

    A failed episode left the limit after its first iteration (1 < length < cap).
    """
    n = np.asarray(lengths, dtype=np.int64)
    failed = (n[:-1] > 1) & (n[:-1] < cap)
    return int((failed & (n[1:] <= 1)).sum()), int(failed.sum())


def authors_prefill_qy() -> np.ndarray:
    """The authors' pre-fill as a quaternion-y trace: the first state, then each next."""
    p = authors.prefill()
    return np.concatenate([[p["qy"].iloc[0]], p["qy_next"].to_numpy()])


def authors_fingerprints() -> dict[str, float]:
    """Every fingerprint of the authors' own output (pre-fill trace and episode log)."""
    return {
        **prefill_fingerprints(authors_prefill_qy()),
        **log_fingerprints(authors.episode_log()["length"].to_numpy()),
    }


def simulate_prefill(
    scenario: str | scenarios.Scenario,
    seed: int = 0,
    iterations: int = PREFILL_ITERATIONS,
) -> np.ndarray:
    """A scenario's counterpart of the authors' pre-fill: random actions, never reset.

    The notebook's pre-fill compared the raw quaternion y with the scaled limit, so it
    never reset: :data:`PREFILL_ITERATIONS` uniformly random choices among the paper's
    10 actions from one reset. The limit is lifted (90 degrees) so the walk is not cut.

    Returns:
        The chassis quaternion's y before the first iteration and after each one.
    """
    e = env_mod.load(scenario, seed=seed, pitch_limit=90.0, max_iterations=iterations)
    rng = np.random.default_rng(seed)
    e.reset_reading()
    qpos, y = e.physics.data.qpos, e.state.world.quat + 2  # orientation()[2], unnamed: fast
    out = np.empty(iterations + 1)
    out[0] = qpos[y]
    for i, a in enumerate(rng.integers(0, len(PAPER_ACTIONS), iterations), 1):
        e.advance(PAPER_ACTIONS[a])
        out[i] = qpos[y]
    return out
