"""Per-run measures of the tidy tables, one value per seed, and the training summaries.

A *full-length* episode is one that reached the iteration cap without leaving the limit
(the training table's ``truncated``): :func:`full_episodes` is the one definition every
measure, summary and check uses. Episode numbers count from 1.

Each measure takes one run's rows (or one rollout's) and returns ``(value, censored)``:
``censored`` is True when the value is a bound rather than a measurement (the event has
not happened yet in a run that may be too short to show it).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pandas as pd

#: The columns that name a training configuration in the tidy tables.
CONFIG_COLUMNS = ("kind", "hidden", "gamma", "alpha", "scenario", "overrides", "max_iterations")


def full_episodes(run: pd.DataFrame) -> np.ndarray:
    """Per episode (in the table's order): True if it reached the iteration cap inside
    the limit. The one definition of a full-length episode."""
    return run["truncated"].to_numpy(dtype=bool)


def _full_in_order(run: pd.DataFrame) -> np.ndarray:
    return full_episodes(run.sort_values("episode"))


def first_full_episode(run: pd.DataFrame) -> tuple[float, bool]:
    """Episode number (from 1) of the first full-length episode; inf (censored) if none."""
    full = np.flatnonzero(_full_in_order(run))
    return (float(full[0] + 1), False) if len(full) else (math.inf, True)


def ever_full(run: pd.DataFrame) -> tuple[float, bool]:
    """1 if any episode reached the cap, else 0 (censored: it might later)."""
    hit = bool(full_episodes(run).any())
    return (1.0 if hit else 0.0), (not hit)


def mean_return_first(run: pd.DataFrame, n: int = 100) -> tuple[float, bool]:
    """Mean return of the first ``n`` episodes (the authors' first moving-average point)."""
    r = run.sort_values("episode")["return"].to_numpy(dtype=float)
    return (float(r[:n].mean()) if len(r) else math.nan), len(r) < n


def mean_return(run: pd.DataFrame) -> tuple[float, bool]:
    """Mean return over all episodes ("for the whole time")."""
    return float(run["return"].mean()), False


def mean_return_last(run: pd.DataFrame, n: int = 100) -> tuple[float, bool]:
    """Mean return of the last ``n`` episodes."""
    r = run.sort_values("episode")["return"].tail(n)
    return (float(r.mean()) if len(r) else math.nan), len(r) < n


def full_fraction_from(run: pd.DataFrame, start: int = 45) -> tuple[float, bool]:
    """Fraction of full-length episodes from episode number ``start`` (from 1) on."""
    tail = _full_in_order(run)[start - 1 :]
    return (float(tail.mean()) if len(tail) else math.nan), len(tail) == 0


def full_fraction_last(run: pd.DataFrame, n: int = 100) -> tuple[float, bool]:
    """Fraction of full-length episodes among the last ``n``."""
    full = _full_in_order(run)
    return float(full[-n:].mean()), len(full) < n


def instability(run: pd.DataFrame) -> tuple[float, bool]:
    """Fraction of episodes after the first full one that are not full (NaN if none)."""
    full = _full_in_order(run)
    idx = np.flatnonzero(full)
    if not len(idx) or idx[0] + 1 >= len(full):
        return math.nan, True
    return float(1.0 - full[idx[0] + 1 :].mean()), False


def moving_average(values, window: int) -> np.ndarray:
    """The authors' moving average: the mean of each ``window`` consecutive values.

    Their notebook (``Notebook/SelfBalanceDeepRLQ.ipynb`` of ``sezan92/self_balancing_robot``,
    commit ``dd9304f``, cells 29 and 32-33; :data:`replication.authors.SOURCE`) computes
    ``np.convolve(values, np.repeat(1.0, window) / window, "valid")`` and plots it against
    its index: the point at episode ``e`` (from 1) averages episodes ``e ... e + window - 1``,
    and the curve ends ``window - 1`` episodes before the run does. Fewer values than
    ``window`` give no point (the notebook's ``convolve`` would swap its arguments);
    ``window`` <= 1 gives the values themselves.
    """
    v = np.asarray(values, dtype=float)
    if window <= 1:
        return v.copy()
    if len(v) < window:
        return np.empty(0)
    return np.convolve(v, np.repeat(1.0, window) / window, "valid")


def moving_average_reaches(
    run: pd.DataFrame, window: int = 100, level: float = 0.95
) -> tuple[float, bool]:
    """The first episode (from 1) from which the mean reward of ``window`` episodes
    reaches ``level`` of the cap, as the authors plotted it (:func:`moving_average`: its
    point at episode ``e`` averages episodes ``e ... e + window - 1``). inf (censored) if
    it never does."""
    r = run.sort_values("episode")["return"].to_numpy(dtype=float)
    cap = float(run["max_iterations"].iloc[0])
    if len(r) < window:
        return math.inf, True
    hit = np.flatnonzero(moving_average(r, window) >= level * cap)
    return (float(hit[0] + 1), False) if len(hit) else (math.inf, True)


#: A run *learned* if at least this share of its last :data:`LEARNED_WINDOW` episodes are
#: full-length (:func:`learned`; the report's measure, :func:`full_fraction_last`).
LEARNED_SHARE = 0.9
LEARNED_WINDOW = 100


def learned(run: pd.DataFrame) -> bool:
    """Did the run learn: are at least :data:`LEARNED_SHARE` of its last
    :data:`LEARNED_WINDOW` episodes full-length? (A run shorter than the window is judged
    on all its episodes.) The one definition the figures' "k of n seeds learn" uses."""
    return bool(full_fraction_last(run, LEARNED_WINDOW)[0] >= LEARNED_SHARE)


def iterations_held(rollout: pd.DataFrame) -> tuple[float, bool]:
    """Iterations a rollout stayed inside the limit (its reward sum)."""
    return float(rollout["reward"].sum()), False


def rms_pitch(rollout: pd.DataFrame) -> tuple[float, bool]:
    """Root-mean-square true pitch of a rollout, degrees (Fig. 8's response, in one number)."""
    return float(np.sqrt(np.mean(rollout["pitch_true_deg"].to_numpy(dtype=float) ** 2))), False


def settling_time(rollout: pd.DataFrame, band: float = 1.0) -> float:
    """Seconds until the true pitch stays within ``band`` degrees for good (inf if it
    never does, 0 if it always did)."""
    outside = np.flatnonzero(np.abs(rollout["pitch_true_deg"].to_numpy(dtype=float)) > band)
    if not len(outside):
        return 0.0
    if outside[-1] == len(rollout) - 1:
        return math.inf
    return float(rollout["time_s"].to_numpy()[outside[-1] + 1])


#: Every measure a claim can name, and what it is in words (``{0}``: its first argument).
MEASURES: dict[str, tuple[Callable[..., tuple[float, bool]], str]] = {
    "first_full_episode": (first_full_episode, "first full-length episode"),
    "ever_full": (ever_full, "share of seeds ever reaching the cap"),
    "mean_return_first": (mean_return_first, "mean reward of the first {0} episodes"),
    "mean_return": (mean_return, "mean reward over all episodes"),
    "full_fraction_from": (full_fraction_from, "share of full episodes from episode {0} on"),
    "full_fraction_last": (full_fraction_last, "share of full episodes in the last {0}"),
    "instability": (instability, "share of failed episodes after the first full one"),
    "iterations_held": (iterations_held, "iterations held in the limit"),
    "moving_average_reaches": (
        moving_average_reaches,
        "first episode whose {0}-episode moving average reaches {1:.0%} of the cap",
    ),
    "rms_pitch": (rms_pitch, "RMS true pitch, degrees"),
}


def run_summary(training: pd.DataFrame) -> pd.DataFrame:
    """Per configuration (over seeds): seeds reaching the cap, the median first full
    episode, the mean reward of the last 100 episodes, and diverged runs."""
    if training is None or len(training) == 0:
        return pd.DataFrame()
    per_run = []
    # One run may appear under two labels (e.g. an ablation that equals a scenario).
    by = ["key", "variant"] if "variant" in training else ["key"]
    for _, run in training.groupby(by, sort=False):
        per_run.append(
            {
                **{c: run[c].iloc[0] for c in CONFIG_COLUMNS},
                **{c: run[c].iloc[0] for c in ("variant", "learner") if c in run},
                "seed": run["seed"].iloc[0],
                "first_full": first_full_episode(run)[0],
                "last100": mean_return_last(run, 100)[0],
                "episodes": len(run),
                "diverged": bool(run["diverged"].any()),
            }
        )
    df = pd.DataFrame(per_run)
    keys = [c for c in ("variant", "learner") if c in df] + list(CONFIG_COLUMNS)
    return (
        df.groupby(keys, sort=False, dropna=False)
        .agg(
            seeds=("seed", "count"),
            reached_cap=("first_full", lambda x: int(np.isfinite(x).sum())),
            first_full_median=("first_full", "median"),
            last100_mean=("last100", "mean"),
            episodes=("episodes", "max"),
            diverged=("diverged", "sum"),
        )
        .reset_index()
    )


def parting_across(training: pd.DataFrame, column: str = "alpha") -> pd.DataFrame:
    """Per configuration and seed: do the runs that differ only in ``column`` coincide?

    Runs with the same kind, network, discount, scenario and seed are compared by their
    per-episode lengths.

    Returns:
        One row per (configuration, seed) with two or more ``column`` values: the config
        columns, ``seed``, the ``column`` values, and ``parted_at`` -- the first episode
        (from 1) at which some run differs from the first, or None if all coincide.
    """
    if training is None or len(training) == 0 or column not in training.columns:
        return pd.DataFrame()
    keys = [c for c in CONFIG_COLUMNS if c != column and c in training.columns]
    rows = []
    for group, g in training.groupby([*keys, "seed"], sort=False, dropna=False):
        runs = {v: r.sort_values("episode")["length"].to_numpy() for v, r in g.groupby(column)}
        if len(runs) < 2:
            continue
        first, *rest = runs.values()
        parted = None
        for r in rest:
            n = min(len(r), len(first))
            diff = np.flatnonzero(r[:n] != first[:n])
            at = int(diff[0]) + 1 if len(diff) else (n + 1 if len(r) != len(first) else None)
            if at is not None:
                parted = at if parted is None else min(parted, at)
        rows.append(
            {
                **dict(zip([*keys, "seed"], group, strict=True)),
                column: sorted(runs),
                "parted_at": parted,
            }
        )
    return pd.DataFrame(rows)


def identical_across(training: pd.DataFrame, column: str = "alpha") -> pd.DataFrame:
    """Configurations whose runs are identical, episode for episode, for every ``column``
    value and every seed: the parameter had no effect (:func:`parting_across`).

    Returns:
        One row per such group: the config columns, the ``column`` values and the seeds.
    """
    parts = parting_across(training, column)
    if not len(parts):
        return pd.DataFrame()
    keys = [c for c in CONFIG_COLUMNS if c != column and c in parts.columns]
    rows = []
    for group, g in parts.groupby(keys, sort=False, dropna=False):
        if g["parted_at"].isna().all():
            rows.append(
                {
                    **dict(zip(keys, group, strict=True)),
                    column: g[column].iloc[0],
                    "seeds": sorted(g["seed"].tolist()),
                }
            )
    return pd.DataFrame(rows)
