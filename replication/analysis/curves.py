"""Learning curves as numbers: per-episode aggregates over seeds, what each seed did, and
the aggregate of a curve's final performance. The figures draw these; nothing here draws.

* :func:`curve_stats` -- per curve and episode, over seeds: the interquartile mean (IQM)
  with a stratified-bootstrap 95 % interval (rliable), the mean and the median; each
  seed first smoothed with the authors' moving average
  (:func:`replication.analysis.measures.moving_average`) if asked.
* :func:`seed_outcomes`, :func:`learned_count`, :func:`reached_count` -- per seed: did it
  learn (:func:`replication.analysis.measures.learned`: >= 90 % of its last 100 episodes
  full-length), and, a different count, did it ever have one full-length episode.
* :func:`seeds_split` -- do a curve's seeds fall into groups a mean would misrepresent.
* :func:`identical_levels` -- the levels of a parameter whose runs are identical.
* :func:`final_summary` -- each seed's final score (its share of full-length episodes
  among the last 100, the measure behind "learned"), the IQM of the scores with a
  stratified-bootstrap interval and their performance profile (rliable).

IQM and intervals follow Agarwal et al. (2021), "Deep RL at the edge of the statistical
precipice", through their library ``rliable``: the IQM is the mean of the middle 50 % of
the runs (:func:`iqm`), the interval the percentile interval of a bootstrap that
resamples runs within each task (the stratified bootstrap; a curve is one task, so it
resamples its seeds). rliable draws from NumPy's global generator: :func:`seeded` fixes
it for each call and restores it, so the same table gives the same intervals.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence

import numpy as np
import pandas as pd
from rliable import library as rly

from replication.analysis import measures
from replication.analysis.stats import CI_LEVEL

#: Bootstrap resamples of the figures' intervals (per episode; the claims use more).
N_BOOT = 1000
#: The authors' smoothing window (their notebook plots a 100-episode moving average).
AUTHORS_MOVING_AVERAGE = 100
#: Seeds whose last-100-episode mean rewards are further apart than this share of the cap
#: are drawn one by one (a mean between two groups would match no seed).
SPLIT_GAP = 0.25
#: The share cut from each end for the interquartile mean.
IQM_CUT = 0.25
#: The thresholds of the performance profiles (final scores are shares in [0, 1]).
PROFILE_TAUS = np.linspace(0.0, 1.0, 101)


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """NumPy's global generator seeded with ``seed`` inside, restored after (rliable's
    stratified bootstrap draws its indices from it)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def iqm(values, axis: int = 0):
    """The interquartile mean along ``axis``, ignoring NaN (missing runs).

    Of the ``n`` values present, the ``int(0.25 n)`` lowest and as many highest are
    dropped and the rest averaged: ``scipy.stats.trim_mean(x, 0.25)``, rliable's
    ``aggregate_iqm``. ``[1, 2, 3, 4, 100]`` gives 3; no value gives NaN.

    Returns:
        A float for 1-D ``values``, else an array without ``axis``.
    """
    v = np.moveaxis(np.asarray(values, dtype=float), axis, 0)
    ordered = np.sort(v, axis=0)  # NaN last
    n = np.sum(~np.isnan(v), axis=0)
    cut = np.floor(IQM_CUT * n).astype(int)
    rank = np.arange(v.shape[0]).reshape(-1, *([1] * (v.ndim - 1)))
    keep = (rank >= cut) & (rank < n - cut)
    count = keep.sum(axis=0)
    total = np.where(keep, ordered, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(count > 0, total / np.maximum(count, 1), math.nan)
    return float(out) if v.ndim == 1 else out


def _flat_iqm(scores: np.ndarray) -> np.ndarray:
    """IQM over runs and tasks (the first two axes), per remaining index."""
    s = scores.reshape(scores.shape[0] * scores.shape[1], *scores.shape[2:])
    return np.atleast_1d(iqm(s, axis=0))


def _scores(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim not in (2, 3) or x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"scores of shape (runs, tasks[, points]) expected, got {x.shape}")
    return x


def iqm_interval(scores, reps: int = N_BOOT, level: float = CI_LEVEL, seed: int = 0):
    """The IQM over runs and tasks, with its stratified-bootstrap interval
    (``rliable.library.get_interval_estimates``, percentile method).

    Args:
        scores: shape ``(runs, tasks)``, or ``(runs, tasks, points)`` for one IQM per point
            (e.g. per episode); NaN is a missing run.
        reps: bootstrap resamples.
        level: the interval's level.
        seed: seeds the resampling (the same seed gives the same interval).

    Returns:
        ``(iqm, lo, hi)``: floats for 2-D ``scores``, arrays over points for 3-D. One run
        gives ``(v, v, v)``.
    """
    x = _scores(scores)
    point = _flat_iqm(x)
    if x.shape[0] < 2:
        lo = hi = point
    else:
        with seeded(seed), np.errstate(invalid="ignore"):
            _, ci = rly.get_interval_estimates(
                {"x": x}, _flat_iqm, reps=reps, confidence_interval_size=level
            )
        lo, hi = ci["x"]
    if x.ndim == 2:
        return float(point[0]), float(lo[0]), float(hi[0])
    return point, lo, hi


def _score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The share of all runs' scores above each ``tau``: rliable's score distribution
    (``run_score_deviation``), for every threshold at once."""
    return (scores.reshape(-1, 1) > taus.reshape(1, -1)).mean(axis=0)


def performance_profile(
    scores, taus=PROFILE_TAUS, reps: int = N_BOOT, level: float = CI_LEVEL, seed: int = 0
):
    """The share of runs scoring above each threshold, with its stratified-bootstrap
    interval (``rliable.library.create_performance_profile`` with the score
    distribution of :func:`_score_distribution`).

    Args:
        scores: final scores, shape ``(runs, tasks)``.
        taus: the thresholds.

    Returns:
        ``(profile, lo, hi)``, arrays over ``taus``.
    """
    x = _scores(scores)
    taus = np.asarray(taus, dtype=float)
    if x.shape[0] < 2:
        profile = _score_distribution(x, taus)
        return profile, profile, profile
    with seeded(seed):
        profiles, cis = rly.create_performance_profile(
            {"x": x},
            taus,
            custom_profile_func=_score_distribution,
            reps=reps,
            confidence_interval_size=level,
        )
    return np.asarray(profiles["x"], dtype=float), cis["x"][0], cis["x"][1]


def cap_of(table: pd.DataFrame, cap: float | None = None) -> float | None:
    """The episode cap: ``cap`` if given, else the table's one ``max_iterations``."""
    if cap is not None:
        return cap
    if "max_iterations" in table and table["max_iterations"].nunique() == 1:
        return float(table["max_iterations"].iloc[0])
    return None


def runs(table: pd.DataFrame) -> Iterator[tuple[object, pd.DataFrame]]:
    """One curve's runs, ``(seed, rows in episode order)``; a run listed twice (one run
    under two labels) counts once."""
    rows = table.drop_duplicates(["seed", "episode"])
    for seed, run in rows.groupby("seed", sort=True):
        yield seed, run.sort_values("episode")


def per_seed_curves(
    table: pd.DataFrame, value: str = "return", moving_average: int | None = None
) -> pd.DataFrame:
    """One curve's seeds side by side: episodes as rows, one column per seed.

    With ``moving_average`` each seed is the authors' moving average of its ``value``
    (:func:`~replication.analysis.measures.moving_average`), indexed by the first episode
    of each window; a seed whose run stopped early is NaN after its last point.
    """
    columns = {}
    for seed, run in runs(table):
        v = run[value].to_numpy(dtype=float)
        episodes = run["episode"].to_numpy()
        if moving_average and moving_average > 1:
            v = measures.moving_average(v, moving_average)
            episodes = episodes[: len(v)]
        columns[seed] = pd.Series(v, index=episodes)
    wide = pd.DataFrame(columns)
    wide.index.name = "episode"
    return wide.sort_index()


def _groups(table: pd.DataFrame, by: Sequence[str]) -> Iterator[tuple[dict, pd.DataFrame]]:
    if not by:
        yield {}, table
        return
    for keys, g in table.groupby(list(by), sort=False, dropna=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        yield dict(zip(by, keys, strict=True)), g


def _with_scenario(table: pd.DataFrame, by: Sequence[str]) -> list[str]:
    """``by``, and ``scenario`` after it if the table has one (every output names it)."""
    by = list(by)
    return by + ["scenario"] if "scenario" in table and "scenario" not in by else by


STAT_COLUMNS = ("episode", "iqm", "iqm_lo", "iqm_hi", "mean", "median", "n_seeds")


def curve_stats(
    table: pd.DataFrame,
    by: Sequence[str],
    value: str = "return",
    moving_average: int | None = None,
    n_boot: int = N_BOOT,
    level: float = CI_LEVEL,
    seed: int = 0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per curve and episode: the IQM over seeds with its stratified-bootstrap interval
    (:func:`iqm_interval`, seeds resampled per episode), the mean and the median.

    Each seed is smoothed first if ``moving_average`` (:func:`per_seed_curves`). A seed
    whose run stopped early (diverged) is missing from later episodes; every statistic
    is over the seeds present.

    Returns:
        ``(summary, per_seed)``: summary columns ``*by, scenario, episode, iqm, iqm_lo,
        iqm_hi, mean, median, n_seeds``; per_seed columns ``*by, scenario, seed, episode,
        value`` (``scenario`` where the table has one).
    """
    by = _with_scenario(table, by)
    rows, per_seed = [], []
    for keys, g in _groups(table, by):
        wide = per_seed_curves(g, value, moving_average)
        if wide.empty:
            continue
        m = wide.to_numpy(dtype=float).T  # (seeds, episodes)
        centre, lo, hi = iqm_interval(m[:, None, :], reps=n_boot, level=level, seed=seed)
        with np.errstate(invalid="ignore"):
            stats = {
                "episode": wide.index.to_numpy(),
                "iqm": centre,
                "iqm_lo": lo,
                "iqm_hi": hi,
                "mean": wide.mean(axis=1, skipna=True).to_numpy(),
                "median": wide.median(axis=1, skipna=True).to_numpy(),
                "n_seeds": wide.notna().sum(axis=1).to_numpy(),
            }
        rows.append(pd.DataFrame({**{k: [v] * len(wide) for k, v in keys.items()}, **stats}))
        long = wide.reset_index().melt(id_vars="episode", var_name="seed", value_name="value")
        long = long.dropna()[["seed", "episode", "value"]]
        for k, v in reversed(list(keys.items())):
            long.insert(0, k, v)
        per_seed.append(long)
    if not rows:
        return (
            pd.DataFrame(columns=[*by, *STAT_COLUMNS]),
            pd.DataFrame(columns=[*by, "seed", "episode", "value"]),
        )
    return pd.concat(rows, ignore_index=True), pd.concat(per_seed, ignore_index=True)


def seed_outcomes(table: pd.DataFrame, by: Sequence[str] = ()) -> pd.DataFrame:
    """Per curve and seed: what the run did.

    Returns:
        Columns ``*by, seed, first_full`` (episode of the first full-length episode, inf
        if none), ``reached`` (any full-length episode), ``final_score`` (share of
        full-length episodes among the last :data:`~replication.analysis.measures.LEARNED_WINDOW`)
        and ``learned`` (:func:`~replication.analysis.measures.learned`).
    """
    by = list(by)
    rows = []
    for keys, g in _groups(table, by):
        for seed, run in runs(g):
            first = measures.first_full_episode(run)[0]
            rows.append(
                {
                    **keys,
                    "seed": seed,
                    "first_full": first,
                    "reached": bool(np.isfinite(first)),
                    "final_score": measures.full_fraction_last(run, measures.LEARNED_WINDOW)[0],
                    "learned": measures.learned(run),
                }
            )
    return pd.DataFrame(
        rows, columns=[*by, "seed", "first_full", "reached", "final_score", "learned"]
    )


def learned_count(table: pd.DataFrame) -> tuple[int, int]:
    """``(k, n)``: ``k`` of one curve's ``n`` seeds learned
    (:func:`~replication.analysis.measures.learned`)."""
    r = seed_outcomes(table)
    return int(r["learned"].sum()), len(r)


def reached_count(table: pd.DataFrame) -> tuple[int, int]:
    """``(k, n)``: ``k`` of one curve's ``n`` seeds had at least one full-length episode
    (not the same as learning: one full episode may be followed by none)."""
    r = seed_outcomes(table)
    return int(r["reached"].sum()), len(r)


def seeds_split(
    table: pd.DataFrame, cap: float | None = None, window: int = AUTHORS_MOVING_AVERAGE
) -> bool:
    """Do one curve's seeds fall into groups a mean would misrepresent?

    True if some seeds learned and others did not (:func:`learned_count`), or if the
    seeds' mean rewards over their last ``window`` episodes, sorted, have a gap wider than
    :data:`SPLIT_GAP` of the cap (of the largest reward if the cap is unknown).
    """
    k, n = learned_count(table)
    if 0 < k < n:
        return True
    last = np.sort([measures.mean_return_last(run, window)[0] for _, run in runs(table)])
    top = cap_of(table, cap) or float(table["return"].max())
    return len(last) > 1 and bool(np.diff(last).max() > SPLIT_GAP * top)


def identical_levels(table: pd.DataFrame, hue: str) -> list[list]:
    """The ``hue`` levels in the table's order (sorted if numbers), those whose runs are
    identical episode for episode for every seed
    (:func:`~replication.analysis.measures.identical_across`) in one group; every other
    level alone."""
    levels = list(dict.fromkeys(table[hue].tolist()))
    if all(isinstance(v, (int, float, np.number)) for v in levels):
        levels = sorted(levels)
    needed = {"length", "seed", "episode"}
    if hue not in measures.CONFIG_COLUMNS or not needed <= set(table.columns) or len(levels) < 2:
        return [[v] for v in levels]
    same = measures.identical_across(table, hue)
    merged = [set(vs) for vs in same[hue]] if len(same) else []
    groups: list[list] = []
    seen: set = set()
    for v in levels:
        if v in seen:
            continue
        group = next((m for m in merged if v in m), {v})
        ordered = [u for u in levels if u in group]
        groups.append(ordered)
        seen.update(ordered)
    return groups


def final_summary(
    table: pd.DataFrame,
    by: Sequence[str],
    reps: int = N_BOOT,
    level: float = CI_LEVEL,
    seed: int = 0,
    profiles: bool = True,
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Per curve: the IQM of its seeds' final scores (:func:`seed_outcomes`) with a
    stratified-bootstrap interval, how many seeds learned and reached the cap, and the
    performance profile of the scores (:func:`performance_profile`; empty unless
    ``profiles``).

    Returns:
        ``(summary, profile, outcomes)``: summary columns ``*by, scenario, n_seeds,
        learned, reached, iqm, iqm_lo, iqm_hi``; profile columns ``*by, scenario, tau,
        share, share_lo, share_hi``; outcomes as :func:`seed_outcomes` returns them.
    """
    by = _with_scenario(table, by)
    outcomes = seed_outcomes(table, by)
    rows, shares = [], []
    for keys, g in _groups(outcomes, by):
        scores = g["final_score"].to_numpy(dtype=float)[:, None]
        centre, lo, hi = iqm_interval(scores, reps=reps, level=level, seed=seed)
        rows.append(
            {
                **keys,
                "n_seeds": len(g),
                "learned": int(g["learned"].sum()),
                "reached": int(g["reached"].sum()),
                "iqm": centre,
                "iqm_lo": lo,
                "iqm_hi": hi,
            }
        )
        if not profiles:
            continue
        share, s_lo, s_hi = performance_profile(scores, reps=reps, level=level, seed=seed)
        shares.append(
            pd.DataFrame(
                {
                    **{k: [v] * len(PROFILE_TAUS) for k, v in keys.items()},
                    "tau": PROFILE_TAUS,
                    "share": share,
                    "share_lo": s_lo,
                    "share_hi": s_hi,
                }
            )
        )
    profile = pd.concat(shares, ignore_index=True) if shares else pd.DataFrame()
    return pd.DataFrame(rows), profile, outcomes
