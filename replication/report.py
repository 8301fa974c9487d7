"""The replication report: every claim of the paper, measured over seeds, with a verdict.

:func:`evaluate_claims` turns the tidy training table (:func:`replication.sweep.run_sweep`)
and the controller rollouts (:func:`replication.experiments.controller_rollouts`) into one
row per claim in :data:`CLAIMS`: the value measured per seed, its mean over seeds with a
95 % percentile-bootstrap interval, and a verdict by :func:`verdict`:

    Each claim is a set S of values of its measure (e.g. "first full episode <= 400").
    With the bootstrap interval I = [lo, hi] of the mean over seeds:
    *reproduced* if I lies inside S, *not reproduced* if I and S do not meet, and
    *inconclusive* if I straddles S's boundary -- or if there are fewer than
    :data:`MIN_SEEDS` seeds, or if the runs are shorter than the claim's horizon while
    some seed has not shown the event yet (a censored value).

Rewards the paper states as a share of its 2000-iteration maximum ("starts from 1750") are
scaled by ``cap / 2000`` for runs with another iteration cap; short-episode rewards
("50-60", a near-random policy's episode length) do not depend on the cap and are not. :func:`write` produces
``results/REPORT.md`` with the claims, the paper-vs-code discrepancies and which choice each
scenario makes (read from :data:`replication.scenarios.REGISTRY`), and provenance.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import importlib.metadata
import json
import math
import os
import platform
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication import paths, scenarios

#: Fewer seeds than this: every verdict is inconclusive.
MIN_SEEDS = 3
#: Bootstrap resamples and level of the claims' intervals.
N_BOOT = 10_000
CI_LEVEL = 0.95
#: The paper's iteration cap: reward thresholds in the text refer to it.
PAPER_CAP = 2000
#: "approximately x": within this relative tolerance.
APPROX = 0.10

VERDICTS = ("reproduced", "not reproduced", "inconclusive")


# ======================================================================================
# Intervals and the verdict rule
# ======================================================================================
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
        f = _fmt
        if self.lo == self.hi:
            return f"= {f(self.lo)}"
        if math.isinf(self.lo):
            return f"{'<=' if self.hi_closed else '<'} {f(self.hi)}"
        if math.isinf(self.hi):
            return f">= {f(self.lo)}" if self.lo_closed else f"> {f(self.lo)}"
        return f"in {'[' if self.lo_closed else '('}{f(self.lo)}, {f(self.hi)}{']' if self.hi_closed else ')'}"


def at_most(x: float) -> Interval:
    """``<= x``."""
    return Interval(hi=x)


def at_least(x: float) -> Interval:
    """``>= x``."""
    return Interval(lo=x)


def greater_than(x: float) -> Interval:
    """``> x``."""
    return Interval(lo=x, lo_closed=False)


def equal_to(x: float) -> Interval:
    """``= x``."""
    return Interval(lo=x, hi=x)


def near(x: float, tolerance: float = APPROX) -> Interval:
    """ "approximately x": ``[x (1 - tol), x (1 + tol)]``."""
    return Interval(lo=x * (1 - tolerance), hi=x * (1 + tolerance))


def between(lo: float, hi: float, tolerance: float = APPROX) -> Interval:
    """ "approximately lo-hi": ``[lo (1 - tol), hi (1 + tol)]``."""
    return Interval(lo=lo * (1 - tolerance), hi=hi * (1 + tolerance))


def bootstrap_ci(
    values: Sequence[float], n_boot: int = N_BOOT, level: float = CI_LEVEL, seed: int = 0
) -> tuple[float, float, float]:
    """Mean and percentile-bootstrap interval of the mean of ``values`` (NaNs dropped).

    Infinite values (an event never seen) are kept: a resample containing one has an
    infinite mean. Quantiles use the inverted empirical CDF (no interpolation), so the
    interval ends are resampled means. One value gives ``(v, v, v)``; none gives NaNs.
    """
    v = np.asarray([x for x in values if not (isinstance(x, float) and math.isnan(x))], dtype=float)
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    mean = float(np.mean(v))
    if v.size == 1:
        return (mean, mean, mean)
    rng = np.random.default_rng(seed)
    with np.errstate(invalid="ignore"):
        means = v[rng.integers(0, v.size, size=(n_boot, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return (mean, float(lo), float(hi))


def verdict(
    lo: float,
    hi: float,
    target: Interval,
    n: int,
    min_seeds: int = MIN_SEEDS,
    short_and_censored: bool = False,
) -> tuple[str, str]:
    """The stated rule: returns ``(verdict, reason)``.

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


# ======================================================================================
# Measures (one value per seed)
# ======================================================================================
def _full(run: pd.DataFrame) -> np.ndarray:
    cap = int(run["max_iterations"].iloc[0])
    return (run["length"].to_numpy() >= cap) & ~run["terminated"].to_numpy(dtype=bool)


def first_full_episode(run: pd.DataFrame) -> tuple[float, bool]:
    """Episode number (from 1) of the first full-length episode; inf (censored) if none."""
    full = np.flatnonzero(_full(run))
    return (float(full[0] + 1), False) if len(full) else (math.inf, True)


def ever_full(run: pd.DataFrame) -> tuple[float, bool]:
    """1 if any episode reached the cap, else 0 (censored: it might later)."""
    hit = bool(_full(run).any())
    return (1.0 if hit else 0.0), (not hit)


def mean_return_first(run: pd.DataFrame, n: int = 100) -> tuple[float, bool]:
    """Mean return of the first ``n`` episodes (the authors' first moving-average point)."""
    r = run.sort_values("episode")["return"].to_numpy(dtype=float)
    return (float(r[:n].mean()) if len(r) else math.nan), len(r) < n


def mean_return(run: pd.DataFrame) -> tuple[float, bool]:
    """Mean return over all episodes ("for the whole time")."""
    return float(run["return"].mean()), False


def full_fraction_from(run: pd.DataFrame, start: int = 45) -> tuple[float, bool]:
    """Fraction of full-length episodes from episode number ``start`` (from 1) on."""
    full = _full(run.sort_values("episode"))
    tail = full[start - 1 :]
    return (float(tail.mean()) if len(tail) else math.nan), len(tail) == 0


def full_fraction_last(run: pd.DataFrame, n: int = 100) -> tuple[float, bool]:
    """Fraction of full-length episodes among the last ``n``."""
    full = _full(run.sort_values("episode"))
    return float(full[-n:].mean()), len(full) < n


def instability(run: pd.DataFrame) -> tuple[float, bool]:
    """Fraction of episodes after the first full one that are not full (NaN if none)."""
    full = _full(run.sort_values("episode"))
    idx = np.flatnonzero(full)
    if not len(idx) or idx[0] + 1 >= len(full):
        return math.nan, True
    return float(1.0 - full[idx[0] + 1 :].mean()), False


def iterations_held(rollout: pd.DataFrame) -> tuple[float, bool]:
    """Iterations a rollout stayed inside the limit (its reward sum)."""
    return float(rollout["reward"].sum()), False


MEASURES: dict[str, Callable[..., tuple[float, bool]]] = {
    "first_full_episode": first_full_episode,
    "ever_full": ever_full,
    "mean_return_first": mean_return_first,
    "mean_return": mean_return,
    "full_fraction_from": full_fraction_from,
    "full_fraction_last": full_fraction_last,
    "instability": instability,
    "iterations_held": iterations_held,
}
_MEASURE_TEXT = {
    "first_full_episode": "first full-length episode",
    "ever_full": "share of seeds ever reaching the cap",
    "mean_return_first": "mean reward of the first {0} episodes",
    "mean_return": "mean reward over all episodes",
    "full_fraction_from": "share of full episodes from episode {0} on",
    "full_fraction_last": "share of full episodes in the last {0}",
    "instability": "share of failed episodes after the first full one",
    "iterations_held": "iterations held in the limit",
}


# ======================================================================================
# The paper's claims
# ======================================================================================
@dataclass(frozen=True)
class Claim:
    """One claim of the paper, as a measure, a selection of runs and a set of values."""

    id: str
    figure: str
    text: str
    """The paper's (or the authors' notebook's) words."""
    source: str
    """``training`` (the sweep table) or ``rollouts`` (controller rollouts)."""
    select: tuple[tuple[str, Any], ...]
    """Column == value filters selecting the runs (or the controller)."""
    measure: str
    target: Interval
    args: tuple = ()
    compare: tuple[tuple[str, Any], ...] | None = None
    """A second selection: the measure is the per-seed difference (first - second)."""
    scale_with_cap: bool = False
    """The target is a reward at the paper's 2000-iteration cap (scaled by cap / 2000)."""
    horizon: int | None = None
    """Episodes the claim needs observed (a censored value in a shorter run decides nothing)."""

    def describe_measure(self) -> str:
        """The measure in words."""
        text = _MEASURE_TEXT[self.measure].format(*self.args)
        return f"{text}, difference" if self.compare else text


def _sel(**kw) -> tuple[tuple[str, Any], ...]:
    return tuple(kw.items())


_Q = {"kind": "qlearning", "gamma": 0.999}
_D1 = {"kind": "dqn", "hidden": "20x20", "gamma": 0.999}
_D2 = {"kind": "dqn", "hidden": "40x40", "gamma": 0.9}

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "Q1",
        "Fig. 4",
        "Q-learning, α 0.7: reaches the maximum accumulated reward within 400 episodes",
        "training",
        _sel(**_Q, alpha=0.7),
        "first_full_episode",
        at_most(400),
        horizon=400,
    ),
    Claim(
        "Q2",
        "Fig. 4",
        "Q-learning, α 0.8: reaches the maximum accumulated reward within 400 episodes",
        "training",
        _sel(**_Q, alpha=0.8),
        "first_full_episode",
        at_most(400),
        horizon=400,
    ),
    Claim(
        "Q3",
        "Fig. 4",
        "Q-learning, α 0.65: never reaches the maximum accumulated reward",
        "training",
        _sel(**_Q, alpha=0.65),
        "ever_full",
        equal_to(0.0),
        horizon=1500,
    ),
    Claim(
        "Q4",
        "Fig. 4",
        "Q-learning: the α 0.7 curve is less stable than the α 0.8 curve",
        "training",
        _sel(**_Q, alpha=0.7),
        "instability",
        greater_than(0.0),
        compare=_sel(**_Q, alpha=0.8),
    ),
    Claim(
        "D1",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.65: starts approximately from 1750",
        "training",
        _sel(**_D1, alpha=0.65),
        "mean_return_first",
        near(1750),
        args=(100,),
        scale_with_cap=True,
        horizon=100,
    ),
    Claim(
        "D2",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.65: reaches the maximum, 2000, within 200 episodes",
        "training",
        _sel(**_D1, alpha=0.65),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "D3",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.7: about 50-60 accumulated reward the whole time",
        "training",
        _sel(**_D1, alpha=0.7),
        "mean_return",
        between(50, 60),
    ),
    Claim(
        "D4",
        "Fig. 6",
        "DQN 2×20, γ 0.999, α 0.8: about 50-60 accumulated reward the whole time",
        "training",
        _sel(**_D1, alpha=0.8),
        "mean_return",
        between(50, 60),
    ),
    Claim(
        "D5",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.7: reaches the highest accumulated reward within 200 episodes",
        "training",
        _sel(**_D2, alpha=0.7),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "D6",
        "Fig. 7",
        "DQN 2×40, γ 0.9, α 0.8: reaches the highest accumulated reward within 200 episodes",
        "training",
        _sel(**_D2, alpha=0.8),
        "first_full_episode",
        at_most(200),
        horizon=200,
    ),
    Claim(
        "N1",
        "notebook log",
        "DQN 2×40, γ 0.9, α 0.7: first full 2000-step episode at 31 (within a factor 2)",
        "training",
        _sel(**_D2, alpha=0.7),
        "first_full_episode",
        Interval(15.5, 62.0),
        horizon=62,
    ),
    Claim(
        "N2",
        "notebook log",
        "DQN 2×40, γ 0.9, α 0.7: nearly every episode full from about 45 on (>= 90 %)",
        "training",
        _sel(**_D2, alpha=0.7),
        "full_fraction_from",
        at_least(0.9),
        args=(45,),
        horizon=46,
    ),
    Claim(
        "C1",
        "Fig. 8",
        "LQR less stable than PID (authors' gains): PID holds longer",
        "rollouts",
        _sel(controller="PID"),
        "iterations_held",
        greater_than(0.0),
        compare=_sel(controller="LQR (authors)"),
    ),
    Claim(
        "C2",
        "Fig. 8",
        "Fuzzy less stable than PID (authors' gains): PID holds longer",
        "rollouts",
        _sel(controller="PID"),
        "iterations_held",
        greater_than(0.0),
        compare=_sel(controller="fuzzy P"),
    ),
    Claim(
        "C3",
        "Fig. 7",
        "DQN (2×40, γ 0.9, α 0.7) is stable after some episodes: >= 90 % full in the last 100",
        "training",
        _sel(**_D2, alpha=0.7),
        "full_fraction_last",
        at_least(0.9),
        args=(100,),
        horizon=100,
    ),
)


# ======================================================================================
# Evaluation
# ======================================================================================
def _select(table: pd.DataFrame, sel: Sequence[tuple[str, Any]]) -> pd.DataFrame:
    mask = np.ones(len(table), dtype=bool)
    for col, val in sel:
        if col not in table.columns:
            return table.iloc[0:0]
        c = table[col]
        if isinstance(val, float):
            mask &= np.isclose(pd.to_numeric(c, errors="coerce").to_numpy(dtype=float), val)
        else:
            mask &= (c == val).to_numpy()
    return table[mask]


def _per_seed(rows: pd.DataFrame, claim: Claim, source: str) -> dict[int, tuple[float, bool]]:
    fn = MEASURES[claim.measure]
    out: dict[int, tuple[float, bool]] = {}
    key = "key" if source == "training" and "key" in rows.columns else "seed"
    for _, run in rows.groupby(key, sort=False):
        out[int(run["seed"].iloc[0])] = fn(run, *claim.args)
    return out


def evaluate_claim(
    claim: Claim,
    training: pd.DataFrame | None,
    rollouts: pd.DataFrame | None,
    min_seeds: int = MIN_SEEDS,
    n_boot: int = N_BOOT,
) -> dict[str, Any]:
    """One row of the claims table (see the module docstring for the rule)."""
    data = training if claim.source == "training" else rollouts
    empty = {
        "id": claim.id,
        "figure": claim.figure,
        "claim": claim.text,
        "measure": claim.describe_measure(),
    }
    if data is None or len(data) == 0:
        return {
            **empty,
            "target": claim.target.describe(),
            "n_seeds": 0,
            "mean": math.nan,
            "ci_lo": math.nan,
            "ci_hi": math.nan,
            "per_seed": "",
            "scenario": "",
            "verdict": "inconclusive",
            "reason": "no data",
        }
    rows = _select(data, claim.select)
    a = _per_seed(rows, claim, claim.source)
    if claim.compare is not None:
        b = _per_seed(_select(data, claim.compare), claim, claim.source)
        seeds = sorted(set(a) & set(b))
        values = {s: (a[s][0] - b[s][0], a[s][1] or b[s][1]) for s in seeds}
    else:
        values = dict(sorted(a.items()))
    finite_or_inf = [v for v, _ in values.values() if not math.isnan(v)]
    mean, lo, hi = bootstrap_ci(finite_or_inf, n_boot=n_boot)
    cap = (
        int(rows["max_iterations"].iloc[0])
        if "max_iterations" in rows.columns and len(rows)
        else PAPER_CAP
    )
    target = claim.target.scaled(cap / PAPER_CAP) if claim.scale_with_cap else claim.target
    episodes_run = (
        int(rows.groupby("seed")["episode"].max().min()) + 1
        if "episode" in rows.columns and len(rows)
        else 0
    )
    censored = any(c for _, c in values.values())
    short = (
        claim.horizon is not None and claim.source == "training" and episodes_run < claim.horizon
    )
    v, why = verdict(
        lo, hi, target, len(finite_or_inf), min_seeds, short_and_censored=short and censored
    )
    scen = ""
    if len(rows) and "scenario" in rows.columns:
        over = rows["overrides"].iloc[0] if "overrides" in rows.columns else ""
        scen = rows["scenario"].iloc[0] + (f" [{over}]" if over else "")
    elif claim.source == "rollouts" and rollouts is not None:
        scen = str(rollouts.attrs.get("scenario", ""))
    return {
        **empty,
        "target": target.describe(),
        "n_seeds": len(finite_or_inf),
        "mean": mean,
        "ci_lo": lo,
        "ci_hi": hi,
        "per_seed": ", ".join(f"{s}: {_fmt(x)}" for s, (x, _) in values.items()),
        "scenario": scen,
        "episodes": episodes_run if claim.source == "training" else None,
        "cap": cap,
        "verdict": v,
        "reason": why,
    }


def evaluate_claims(
    training: pd.DataFrame | None,
    rollouts: pd.DataFrame | None,
    claims: Sequence[Claim] = CLAIMS,
    min_seeds: int = MIN_SEEDS,
    n_boot: int = N_BOOT,
) -> pd.DataFrame:
    """The claims table: one row per claim."""
    return pd.DataFrame([evaluate_claim(c, training, rollouts, min_seeds, n_boot) for c in claims])


# ======================================================================================
# Discrepancies and provenance
# ======================================================================================
#: Every paper-vs-code discrepancy of ``shared/reference/original-setup.md``, and the field
#: that decides it (``scenario.<field>``, ``agent.<field>`` or ``<module>.<NAME>``).
DISCREPANCIES: tuple[dict[str, str], ...] = (
    {
        "item": "pitch the agents read",
        "paper": "pitch angle (true pitch, degrees)",
        "code": "imu.orientation.y * 180/3.14 (≈ half the pitch)",
        "field": "scenario.pitch_reading",
    },
    {
        "item": "episode limit",
        "paper": "±5°",
        "code": "0.085 * 180/3.14 quat-y 'degrees' (9.75° true)",
        "field": "scenario.pitch_limit",
    },
    {
        "item": "length of one iteration",
        "paper": "not stated (ROS service latency)",
        "code": "≈ 1 physics step (random-policy episode lengths of the log)",
        "field": "scenario.control_period",
    },
    {
        "item": "command update",
        "paper": "not stated",
        "code": "diff-drive plugin updateRate 10 Hz (0.1 s hold)",
        "field": "scenario.command_hold",
    },
    {
        "item": "chassis centre of mass",
        "paper": "not stated",
        "code": "URDF +0.0375 m (box front face)",
        "field": "scenario.com_x",
    },
    {
        "item": "wheel torque",
        "paper": "not stated",
        "code": "wheelTorque 10 N·m",
        "field": "scenario.torque_limit",
    },
    {
        "item": "initial state",
        "paper": "reset, wait 1 s",
        "code": "Gazebo reset (upright); the 1 s wait is not modelled (with the URDF CoM the "
        "robot leaves ±5° within 0.12 s, so the authors' wait must have been paused)",
        "field": "scenario.init_tilt",
    },
    {
        "item": "iterations per episode / maximum reward",
        "paper": "2000 iterations; Q-learning maximum written 200",
        "code": "2000",
        "field": "scenario.max_iterations",
    },
    {
        "item": "Q-learning update",
        "paper": "Q ← Q + α(r + γ max Q′) (Eq. 1, no −Q)",
        "code": "— (not published)",
        "field": "agent.update_rule",
    },
    {
        "item": "DQN target",
        "paper": "Q_pred ← r, or r + γ max Q(s′)",
        "code": "Q[a] ← Q[a] + α·r, or Q[a] + α(r + γ max Q(s′)); no target network",
        "field": "agent.target_rule",
    },
    {
        "item": "DQN loss / optimiser",
        "paper": "'abs' loss",
        "code": "mean absolute error, Adam lr 0.01",
        "field": "agent.loss",
    },
    {
        "item": "degrees per radian",
        "paper": "—",
        "code": "180/3.1416 in the PID, fuzzy and LQR nodes; 180/3.14 in the DQN notebook",
        "field": "controllers.CONTROLLER_SCALE",
    },
    {
        "item": "exploration",
        "paper": "ε-greedy, ε not given",
        "code": "ε from 1, × 0.999 per random action",
        "field": "agent.exploration",
    },
    {
        "item": "replay / training",
        "paper": "random minibatch at the end of every episode",
        "code": "deque 1000, 1000 random pre-fill steps, one fit of 100 per episode",
        "field": "agent.memory",
    },
    {
        "item": "action units",
        "paper": "±10 … ±200 m/s",
        "code": "cmd_vel.linear.x = v (m/s)",
        "field": "agent.actions",
    },
)


def _agent_default(name: str) -> str:
    from replication.agents import DQNConfig, QLearningConfig

    values = []
    for label, cfg in (("Q-learning", QLearningConfig()), ("DQN", DQNConfig())):
        if hasattr(cfg, name):
            v = getattr(cfg, name)
            if dataclasses.is_dataclass(v):
                v = getattr(v, "schedule", v)
            if isinstance(v, tuple) and len(v) > 4:
                v = f"{len(v)} values {_fmt(v[0])} … {_fmt(v[-1])}"
            values.append(f"{label}: {_fmt(v)}")
    return "; ".join(values) or "—"


def discrepancy_table() -> pd.DataFrame:
    """Each discrepancy, what decides it, and the choice of every registered scenario.

    Scenario fields are read from :data:`replication.scenarios.REGISTRY` (one column per
    scenario); agent fields do not depend on the scenario and show the agents' default
    configs (column ``default in code``), which every sweep uses unless a field is given;
    other fields (``module.NAME``) show that constant of ``replication.<module>``.
    """
    rows = []
    for d in DISCREPANCIES:
        where, name = d["field"].split(".", 1)
        row = {
            "item": d["item"],
            "paper says": d["paper"],
            "code says": d["code"],
            "decided by": d["field"],
        }
        for sc_name, sc in scenarios.REGISTRY.items():
            row[f"`{sc_name}`"] = _fmt(getattr(sc, name)) if where == "scenario" else "·"
        if where == "agent":
            row["default in code"] = _agent_default(name)
        elif where == "scenario":
            row["default in code"] = "·"
        else:
            module = importlib.import_module(f"replication.{where}")
            row["default in code"] = f"{where}.{name} = {_fmt(getattr(module, name))}"
        rows.append(row)
    return pd.DataFrame(rows)


PACKAGES = (
    "mujoco",
    "dm-control",
    "numpy",
    "scipy",
    "torch",
    "pandas",
    "pyarrow",
    "matplotlib",
    "seaborn",
    "scikit-fuzzy",
    "control",
    "rerun-sdk",
    "papermill",
    "jupytext",
    "dask",
    "distributed",
)


def _git(*args: str) -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(paths.REPO_ROOT), *args], capture_output=True, text=True, timeout=10
        )
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def provenance(
    seeds: Sequence[int] = (),
    runs: pd.DataFrame | None = None,
    pipeline: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Commit, lock hash, package versions, machine, and the sweep's wall time and speed."""
    commit = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    lock = paths.ENVIRONMENT_LOCK
    versions = {}
    for p in PACKAGES:
        try:
            versions[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            versions[p] = "not installed"
    out: dict[str, Any] = {
        "git_commit": (commit or "unknown") + (" (uncommitted changes)" if dirty else ""),
        "environment_lock_sha256": hashlib.sha256(lock.read_bytes()).hexdigest()
        if lock.is_file()
        else "missing",
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "seeds": list(seeds),
        "packages": versions,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
    }
    if runs is not None and len(runs):
        wall = float(pd.to_numeric(runs.get("wall_time_s"), errors="coerce").sum())
        its = int(pd.to_numeric(runs.get("iterations"), errors="coerce").fillna(0).sum())
        out["sweep"] = {
            "runs": int(len(runs)),
            "compute_time_s": wall,
            "iterations": its,
            "iterations_per_s": its / wall if wall > 0 else math.nan,
            "hosts": sorted(set(map(str, runs.get("host", pd.Series(dtype=str)).dropna()))),
        }
    if pipeline:
        out["pipeline"] = dict(pipeline)
    return out


def read_pipeline_log() -> dict[str, Any]:
    """The timings :mod:`replication.pipeline` wrote so far (empty if none)."""
    p = paths.pipeline_log()
    try:
        return json.loads(p.read_text()) if p.is_file() else {}
    except json.JSONDecodeError:
        return {}


# ======================================================================================
# Markdown
# ======================================================================================
def _fmt(x: Any) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if math.isnan(x):
            return "—"
        if math.isinf(x):
            return "never" if x > 0 else "−∞"
        return f"{x:.4g}"
    if isinstance(x, tuple):
        return "(" + ", ".join(_fmt(v) for v in x) + ")"
    if isinstance(x, list):
        return ", ".join(_fmt(v) for v in x)
    return str(x)


def markdown_table(df: pd.DataFrame) -> str:
    """A DataFrame as a GitHub-flavoured Markdown table (``|`` in cells escaped)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        cells = [_fmt(v).replace("|", "\\|").replace("\n", " ") for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def claims_markdown(claims: pd.DataFrame) -> str:
    """The claims table as shown in the report."""
    shown = pd.DataFrame(
        {
            "#": claims["id"],
            "source": claims["figure"],
            "claim (paper)": claims["claim"],
            "measure": claims["measure"],
            "claim holds if": claims["target"],
            "measured: mean [95% CI]": [
                f"{_fmt(m)} [{_fmt(lo)}, {_fmt(hi)}]"
                for m, lo, hi in zip(claims["mean"], claims["ci_lo"], claims["ci_hi"], strict=True)
            ],
            "seeds": claims["n_seeds"],
            "per seed": claims["per_seed"],
            "scenario": claims["scenario"],
            "verdict": [
                f"**{v}** ({r})" for v, r in zip(claims["verdict"], claims["reason"], strict=True)
            ],
        }
    )
    return markdown_table(shown)


def run_summary(training: pd.DataFrame) -> pd.DataFrame:
    """Per configuration (over seeds): first full episode and mean reward of the last 100."""
    if training is None or len(training) == 0:
        return pd.DataFrame()
    per_run = []
    # One run may appear under two labels (e.g. an ablation that equals a scenario).
    by = ["key", "variant"] if "variant" in training else ["key"]
    for _, run in training.groupby(by, sort=False):
        f, _ = first_full_episode(run)
        last = run.sort_values("episode")["return"].tail(100).mean()
        per_run.append(
            {
                **{
                    c: run[c].iloc[0]
                    for c in (
                        "kind",
                        "hidden",
                        "gamma",
                        "alpha",
                        "scenario",
                        "overrides",
                        "max_iterations",
                    )
                },
                **{c: run[c].iloc[0] for c in ("variant", "learner") if c in run},
                "seed": run["seed"].iloc[0],
                "first_full": f,
                "last100": last,
                "episodes": len(run),
                "diverged": bool(run["diverged"].any()),
            }
        )
    df = pd.DataFrame(per_run)
    keys = ["kind", "hidden", "gamma", "alpha", "scenario", "overrides", "max_iterations"]
    keys = [c for c in ("variant", "learner") if c in df] + keys
    out = (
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
    return out


def identical_across(training: pd.DataFrame, column: str = "alpha") -> pd.DataFrame:
    """Configurations whose runs are identical, episode for episode, for every ``column`` value.

    Runs that differ only in ``column`` (same kind, network, discount, scenario and seed)
    are compared by their per-episode lengths; a group is listed when every seed's runs
    coincide although ``column`` takes several values -- the parameter had no effect.

    Returns:
        One row per such group: the config columns, the ``column`` values and the seeds.
    """
    if training is None or len(training) == 0 or column not in training.columns:
        return pd.DataFrame()
    keys = [
        c
        for c in ("kind", "hidden", "gamma", "alpha", "scenario", "overrides", "max_iterations")
        if c != column
    ]
    keys = [k for k in keys if k in training.columns]
    rows = []
    for group, g in training.groupby(keys, sort=False, dropna=False):
        values = sorted(g[column].unique())
        if len(values) < 2:
            continue
        same = True
        for _, by_seed in g.groupby("seed"):
            runs = [
                r.sort_values("episode")["length"].to_numpy() for _, r in by_seed.groupby(column)
            ]
            if len(runs) < 2 or any(
                len(r) != len(runs[0]) or (r != runs[0]).any() for r in runs[1:]
            ):
                same = False
                break
        if same:
            rows.append(
                {
                    **dict(zip(keys, group, strict=True)),
                    column: values,
                    "seeds": sorted(g["seed"].unique()),
                }
            )
    return pd.DataFrame(rows)


def build(
    claims: pd.DataFrame,
    training: pd.DataFrame | None = None,
    controllers: pd.DataFrame | None = None,
    settings: Mapping[str, Any] | None = None,
    prov: Mapping[str, Any] | None = None,
    figures: Sequence[str | Path] = (),
    min_seeds: int = MIN_SEEDS,
) -> str:
    """The report's Markdown text.

    Args:
        claims: :func:`evaluate_claims` output.
        training: the tidy training table (for the per-configuration summary).
        controllers: :func:`replication.experiments.rollout_summary` output.
        settings: scenario, seeds, episodes, iterations as run.
        prov: :func:`provenance` output.
        figures: figure files to link (relative to the report, if under the results root).
        min_seeds: the rule's minimum number of seeds (stated in the text).
    """
    settings = dict(settings or {})
    counts = claims["verdict"].value_counts().reindex(list(VERDICTS), fill_value=0)
    out = [
        "# Replication report: Rahman, Rashid & Hossain (2018), arXiv 1807.08272",
        "",
        "Q-learning and DQN for a self-balancing robot, replicated in MuJoCo/dm_control. "
        "Generated by `notebooks/06_report.py` (`make replicate`); do not edit by hand.",
        "",
        "**Settings:** "
        + ", ".join(
            f"{k} = `{_fmt(v) if not isinstance(v, list) else v}`" for k, v in settings.items()
        ),
        "",
        f"**Verdicts:** {counts['reproduced']} reproduced, {counts['not reproduced']} not reproduced, "
        f"{counts['inconclusive']} inconclusive, of {len(claims)} claims.",
        "",
        "## Claims",
        "",
        "Each claim is a set of values of its measure (column *claim holds if*); each seed gives one "
        "value; the interval is a 95 % percentile bootstrap of the mean over seeds "
        f"({N_BOOT} resamples). **Rule:** *reproduced* if the interval lies inside the set, *not reproduced* "
        "if it lies wholly outside, *inconclusive* if it straddles the boundary, if fewer than "
        f"{min_seeds} seeds were run, or if the runs are shorter than the claim's horizon while some seed has "
        "not shown the event yet. 'Full-length' means the episode reached the iteration cap; episode numbers "
        "count from 1; 'never' is an event not seen in the run. A reward the paper states as a share of "
        f"its {PAPER_CAP}-iteration maximum (D1's 1750) is scaled by cap/{PAPER_CAP}; short-episode "
        f"rewards (D3, D4) are not. 'Approximately' is ±{APPROX:.0%}.",
        "",
        claims_markdown(claims),
        "",
    ]
    if training is not None and len(training):
        out += ["## Training runs per configuration", "", markdown_table(run_summary(training)), ""]
        same = identical_across(training, "alpha")
        if len(same):
            out += [
                "**α had no effect** in these configurations: for every seed, the runs with "
                "different α are identical episode for episode. (With the DQN defaults -- the "
                "authors' target Q[a] + α·(r + γ max Q′) and a mean-absolute-error loss -- the "
                "loss gradient on Q[a] is sign(−α·(r + γ max Q′))/N = −sign(r + γ max Q′)/N for "
                "every α > 0: α cancels.)",
                "",
                markdown_table(same),
                "",
            ]
    if controllers is not None and len(controllers):
        by = ["scenario", "controller"] if "scenario" in controllers else ["controller"]
        summ = (
            controllers.groupby(by, sort=False)
            .agg(
                seeds=("seed", "count"),
                held_mean=("iterations_held", "mean"),
                held_min=("iterations_held", "min"),
                rms_pitch_deg=("rms_pitch_deg", "mean"),
                max_abs_command=("max_abs_command", "max"),
            )
            .reset_index()
        )
        out += ["## Controllers (Fig. 8)", "", markdown_table(summ), ""]
    out += [
        "## Paper vs code: every discrepancy, and the choice of each scenario",
        "",
        "From `shared/reference/original-setup.md`; scenario columns are read from "
        "`replication.scenarios.REGISTRY`, agent choices from the agents' default configs.",
        "",
        markdown_table(discrepancy_table()),
        "",
        "Fields in which `learnable` deviates from `paper`: "
        + ", ".join(f"`{k}`" for k in scenarios.LEARNABLE_DEVIATIONS)
        + " (notebook 05's ablation measures each).",
    ]
    out.append("")
    if figures:
        out += ["## Figures", ""]
        root = paths.results()
        for f in figures:
            p = Path(f)
            rel = p.relative_to(root) if p.is_absolute() and p.is_relative_to(root) else p
            out.append(f"- [{p.name}]({rel.as_posix()})")
        out.append("")
    if prov:
        prov = dict(prov)
        pkgs = prov.pop("packages", {})
        sweep_info = prov.pop("sweep", None)
        pipe = prov.pop("pipeline", None)
        out += ["## Provenance", ""]
        out += [f"- {k.replace('_', ' ')}: `{v}`" for k, v in prov.items()]
        if sweep_info:
            out.append(
                f"- sweep: {sweep_info['runs']} runs, {sweep_info['compute_time_s']:.1f} s of compute, "
                f"{sweep_info['iterations']} iterations, {sweep_info['iterations_per_s']:.0f} iterations/s, "
                f"hosts {', '.join(sweep_info['hosts']) or '—'}"
            )
        if pipe:
            total = pipe.get("total_s")
            steps = ", ".join(f"{k} {v:.0f} s" for k, v in pipe.get("notebooks", {}).items())
            out.append(f"- pipeline: {steps}" + (f"; total {total:.0f} s" if total else ""))
        out.append("- packages: " + ", ".join(f"{k} {v}" for k, v in pkgs.items()))
        out.append("")
    return "\n".join(out)


def write(text: str, path: str | Path | None = None) -> Path:
    """Writes the report (default ``results/REPORT.md``)."""
    p = Path(path) if path is not None else paths.report()
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p
