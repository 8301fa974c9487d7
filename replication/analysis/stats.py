"""Intervals, the one bootstrap, and the stated verdict rule.

The rule (``tests/test_report.py`` checks it on constructed cases): each claim is a set S
of values of its measure (an :class:`Interval`, e.g. "first full episode <= 400"). With
the bootstrap interval I = [lo, hi] of the mean over seeds:

* *reproduced* if I lies inside S,
* *not reproduced* if I and S do not meet,
* *inconclusive* if I straddles S's boundary -- or if there are fewer than
  :data:`MIN_SEEDS` seeds, or if the runs are shorter than the claim's horizon while
  some seed has not shown the event yet (a censored value).

:func:`bootstrap` is the percentile bootstrap of the claims' intervals (over per-seed
values); the figures' intervals are rliable's stratified bootstrap of the interquartile
mean (:mod:`.curves`).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from replication.analysis.display import fmt

#: Fewer seeds than this: every verdict is inconclusive.
MIN_SEEDS = 3
#: Bootstrap resamples and level of the claims' intervals.
N_BOOT = 10_000
CI_LEVEL = 0.95
#: "approximately x": within this relative tolerance.
APPROX = 0.10

VERDICTS = ("reproduced", "not reproduced", "inconclusive")


@dataclass(frozen=True)
class Interval:
    """A set of real values ``lo <= x <= hi`` (ends open or closed; infinite allowed)."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_closed: bool = True
    hi_closed: bool = True

    def contains(self, x: float) -> bool:
        """True if ``x`` is in the set."""
        if math.isnan(x):
            return False
        above = x >= self.lo if self.lo_closed else x > self.lo
        below = x <= self.hi if self.hi_closed else x < self.hi
        return above and below

    def covers(self, lo: float, hi: float) -> bool:
        """True if all of ``[lo, hi]`` is in the set."""
        return self.contains(lo) and self.contains(hi)

    def meets(self, lo: float, hi: float) -> bool:
        """True if ``[lo, hi]`` and the set share a point."""
        if math.isnan(lo) or math.isnan(hi):
            return False
        left = hi >= self.lo if self.lo_closed else hi > self.lo
        right = lo <= self.hi if self.hi_closed else lo < self.hi
        return left and right

    def scaled(self, factor: float) -> Interval:
        """Both ends times ``factor`` (> 0)."""
        return dataclasses.replace(self, lo=self.lo * factor, hi=self.hi * factor)

    def describe(self) -> str:
        """``<= 400``, ``> 0``, ``= 0``, ``in [1575, 1925]``."""
        if self.lo == self.hi:
            return f"= {fmt(self.lo)}"
        if math.isinf(self.lo):
            return f"{'<=' if self.hi_closed else '<'} {fmt(self.hi)}"
        if math.isinf(self.hi):
            return f">= {fmt(self.lo)}" if self.lo_closed else f"> {fmt(self.lo)}"
        left, right = "[" if self.lo_closed else "(", "]" if self.hi_closed else ")"
        return f"in {left}{fmt(self.lo)}, {fmt(self.hi)}{right}"


def at_most(x: float) -> Interval:
    """``<= x``."""
    return Interval(hi=x)


def at_least(x: float) -> Interval:
    """``>= x``."""
    return Interval(lo=x)


def greater_than(x: float) -> Interval:
    """``> x``."""
    return Interval(lo=x, lo_closed=False)


def less_than(x: float) -> Interval:
    """``< x``."""
    return Interval(hi=x, hi_closed=False)


def equal_to(x: float) -> Interval:
    """``= x``."""
    return Interval(lo=x, hi=x)


def near(x: float, tolerance: float = APPROX) -> Interval:
    """ "approximately x": ``[x (1 - tol), x (1 + tol)]``."""
    return Interval(lo=x * (1 - tolerance), hi=x * (1 + tolerance))


def between(lo: float, hi: float, tolerance: float = APPROX) -> Interval:
    """ "approximately lo-hi": ``[lo (1 - tol), hi (1 + tol)]``."""
    return Interval(lo=lo * (1 - tolerance), hi=hi * (1 + tolerance))


def bootstrap(values, n_boot: int = N_BOOT, level: float = CI_LEVEL, seed: int = 0):
    """Mean over the last axis, and a percentile-bootstrap interval of that mean.

    The last axis (seeds) is resampled with replacement ``n_boot`` times; the interval
    is the ``(1 - level)/2`` and ``(1 + level)/2`` quantiles of the resampled means, by
    the inverted empirical CDF (no interpolation), so its ends are resampled means.
    NaN is a missing value (a seed whose run stopped early): means are over the values
    present. Infinite values (an event never seen) are kept: a resample containing one
    has an infinite mean. One value gives ``(v, v, v)``; none gives NaNs.

    Args:
        values: shape ``(n,)`` (one interval) or ``(rows, n)`` (one interval per row,
            e.g. per episode, with the same resampled seeds for every row).
        n_boot: resamples (the claims use :data:`N_BOOT`, the figures fewer).
        level: the interval's level.
        seed: the resampling seed (the same seed gives the same interval).

    Returns:
        ``(mean, lo, hi)``: floats for 1-D ``values``, arrays of length ``rows`` for 2-D.
    """
    v = np.asarray(values, dtype=float)
    flat = v.ndim == 1
    m = v.reshape(1, -1) if flat else v
    n = m.shape[-1]
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows give NaN, silently
        mean = np.nanmean(m, axis=-1) if n else np.full(m.shape[0], math.nan)
        if n <= 1:
            lo = hi = mean
        else:
            idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
            means = np.nanmean(m[:, idx], axis=-1)  # (rows, n_boot)
            q = [(1 - level) / 2, (1 + level) / 2]
            lo, hi = np.nanquantile(means, q, axis=-1, method="inverted_cdf")
    if flat:
        return float(mean[0]), float(lo[0]), float(hi[0])
    return mean, lo, hi


def verdict(
    lo: float,
    hi: float,
    target: Interval,
    n: int,
    min_seeds: int = MIN_SEEDS,
    short_and_censored: bool = False,
) -> tuple[str, str]:
    """The stated rule (module docstring): returns ``(verdict, reason)``.

    Args:
        lo, hi: the bootstrap interval of the measured mean.
        target: the set of values for which the claim holds.
        n: number of seeds measured.
        min_seeds: fewer seeds give ``inconclusive``.
        short_and_censored: the runs are shorter than the claim's horizon and some seed
            has not shown the event (its value is a bound, not a measurement).
    """
    if n == 0 or math.isnan(lo) or math.isnan(hi):
        return (
            "inconclusive",
            "runs shorter than the claim's horizon" if short_and_censored else "no data",
        )
    if n < min_seeds:
        return "inconclusive", f"{n} seed{'s' if n != 1 else ''} < {min_seeds}"
    if short_and_censored:
        return "inconclusive", "runs shorter than the claim's horizon"
    if target.covers(lo, hi):
        return "reproduced", "interval inside the claim"
    if not target.meets(lo, hi):
        return "not reproduced", "interval outside the claim"
    return "inconclusive", "interval straddles the claim's boundary"


# --- the authors' one run as a draw: where it falls among the seeds ---------------------------
#: The share of the seeds' values a matching authors' value must lie within (central).
MATCH_LEVEL = 0.95


def _finite_or_inf(values) -> np.ndarray:
    """The values without NaN; +inf stands for a censored value (the event not yet seen)."""
    v = np.asarray(list(values), dtype=float)
    return np.sort(v[~np.isnan(v)])


def central_range(values, level: float = MATCH_LEVEL) -> tuple[float, float]:
    """The central ``level`` of the seeds' values: what is left after trimming
    floor(q n) values from each end, q = (1 - level) / 2 (for 30 seeds nothing: the least
    and the greatest; for 40, one from each end; for 80, two). Censored values (+inf) sort
    last, so the upper end is +inf when more than q of the seeds are censored. It does not
    widen as seeds are added: it estimates the population's central range."""
    v = _finite_or_inf(values)
    if not len(v):
        return math.nan, math.nan
    k = math.floor((1.0 - level) / 2.0 * len(v) + 1e-9)
    return float(v[k]), float(v[len(v) - 1 - k])


def percentile_of(x: float, values) -> float:
    """Where ``x`` falls among the values, 0-100, ties counted half (mid-rank); censored
    values (+inf) are above any finite ``x``."""
    v = _finite_or_inf(values)
    if not len(v) or math.isnan(x):
        return math.nan
    below, tied = float(np.sum(v < x)), float(np.sum(v == x))
    return 100.0 * (below + 0.5 * tied) / len(v)


def wilson(k: int, n: int, level: float = CI_LEVEL) -> tuple[float, float]:
    """Wilson score interval of a proportion k / n (NaN for n = 0)."""
    if n <= 0:
        return math.nan, math.nan
    z = NormalDist().inv_cdf(0.5 + level / 2.0)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
