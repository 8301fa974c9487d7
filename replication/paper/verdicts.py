"""The claims measured: one row per claim, the value per seed, its mean over seeds with a
95 % percentile-bootstrap interval, and the verdict of the stated rule.

:func:`evaluate_claims` turns the tidy training table
(:func:`replication.runs.sweep.run_sweep`) and the controller rollouts
(:func:`replication.paper.experiments.controller_rollouts`) into the claims table of the
report. Rewards the paper states as a share of its 2000-iteration maximum ("starts from
1750") are scaled by ``cap / 2000`` for runs with another iteration cap; short-episode
rewards ("50-60", a near-random policy's episode length) do not depend on the cap and are
not. The rule itself is :func:`replication.analysis.stats.verdict`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from replication.analysis.display import fmt
from replication.analysis.measures import MEASURES
from replication.analysis.stats import MIN_SEEDS, N_BOOT, bootstrap, verdict
from replication.paper.claims import CLAIMS, Claim
from replication.paper.settings import ITERATIONS


def _select(table: pd.DataFrame, sel: Sequence[tuple[str, Any]]) -> pd.DataFrame:
    """Rows where every column equals its value (a tuple: any of its values)."""
    mask = np.ones(len(table), dtype=bool)
    for col, val in sel:
        if col not in table.columns:
            return table.iloc[0:0]
        c = table[col]
        options = val if isinstance(val, tuple) else (val,)
        if all(isinstance(v, float) for v in options):
            x = pd.to_numeric(c, errors="coerce").to_numpy(dtype=float)
            mask &= np.logical_or.reduce([np.isclose(x, v) for v in options])
        else:
            mask &= c.isin(options).to_numpy()
    return table[mask]


def _per_seed(
    rows: pd.DataFrame, measure: str, args: tuple, source: str
) -> dict[int, tuple[float, bool]]:
    """Seed -> (value, censored): the measure of each run (or rollout); a seed with several
    selected runs (a claim over several alphas) gets their mean, censored if any is."""
    fn = MEASURES[measure][0]
    found: dict[int, list[tuple[float, bool]]] = {}
    key = "key" if source == "training" and "key" in rows.columns else "seed"
    for _, run in rows.groupby(key, sort=False):
        found.setdefault(int(run["seed"].iloc[0]), []).append(fn(run, *args))
    return {
        seed: (float(np.mean([v for v, _ in vals])), any(c for _, c in vals))
        for seed, vals in found.items()
    }


def _values(data, claim: Claim, rows, measure: str) -> dict[int, tuple[float, bool]]:
    """Per seed: the claim's measure, or its difference against the comparison."""
    a = _per_seed(rows, measure, claim.args, claim.source)
    if claim.compare is None:
        return dict(sorted(a.items()))
    b = _per_seed(_select(data, claim.compare), measure, claim.args, claim.source)
    return {s: (a[s][0] - b[s][0], a[s][1] or b[s][1]) for s in sorted(set(a) & set(b))}


def per_seed_values(
    claim: Claim, training: pd.DataFrame, iterations: int = ITERATIONS
) -> dict[int, tuple[float, bool]]:
    """Seed -> (the claim's measure, censored) over a training table's runs at the claim's
    cap (its own, or ``iterations``)."""
    data = training
    if "max_iterations" in data.columns:
        data = data[data["max_iterations"] == (claim.cap or iterations)]
    return _values(data, claim, _select(data, claim.select), claim.measure)


#: A claims-table row's values where no run or rollout is selected.
_NO_DATA = {
    "n_seeds": 0,
    "mean": math.nan,
    "ci_lo": math.nan,
    "ci_hi": math.nan,
    "per_seed": "",
    "scenario": "",
    "verdict": "inconclusive",
    "reason": "no data",
}


def _scenario_of(claim: Claim, rows: pd.DataFrame, rollouts: pd.DataFrame | None) -> str:
    """The scenario (and its overrides) a claim was measured in."""
    if len(rows) and "scenario" in rows.columns:
        over = rows["overrides"].iloc[0] if "overrides" in rows.columns else ""
        return rows["scenario"].iloc[0] + (f" [{over}]" if over else "")
    if claim.source == "rollouts" and rollouts is not None:
        return str(rollouts.attrs.get("scenario", ""))
    return ""


def evaluate_claim(
    claim: Claim,
    training: pd.DataFrame | None,
    rollouts: pd.DataFrame | None,
    min_seeds: int = MIN_SEEDS,
    n_boot: int = N_BOOT,
    iterations: int = ITERATIONS,
) -> dict[str, Any]:
    """One row of the claims table (see the module docstring for the rule).

    ``iterations`` is the replication's iteration cap: a training claim measures the runs
    of that cap, or of its own :attr:`Claim.cap`.
    """
    data = training if claim.source == "training" else rollouts
    if claim.source == "training" and data is not None and "max_iterations" in data.columns:
        data = data[data["max_iterations"] == (claim.cap or iterations)]
    empty = {
        "id": claim.id,
        "figure": claim.figure,
        "claim": claim.text,
        "measure": claim.describe_measure(),
    }
    if data is None or len(data) == 0:
        return {**empty, **_NO_DATA, "target": claim.target.describe()}
    rows = _select(data, claim.select)
    values = _values(data, claim, rows, claim.measure)
    target, tie = claim.target, ""
    if claim.tiebreak is not None and values and all(v == 0.0 for v, _ in values.values()):
        measure, target = claim.tiebreak
        values = _values(data, claim, rows, measure)
        tie = f"every seed tied: judged on {MEASURES[measure][1]}; "
    finite_or_inf = [v for v, _ in values.values() if not math.isnan(v)]
    mean, lo, hi = bootstrap(finite_or_inf, n_boot=n_boot)
    cap = (
        int(rows["max_iterations"].iloc[0])
        if "max_iterations" in rows.columns and len(rows)
        else ITERATIONS
    )
    target = target.scaled(cap / ITERATIONS) if claim.scale_with_cap else target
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
    return {
        **empty,
        "target": target.describe(),
        "n_seeds": len(finite_or_inf),
        "mean": mean,
        "ci_lo": lo,
        "ci_hi": hi,
        "per_seed": ", ".join(f"{s}: {fmt(x)}" for s, (x, _) in values.items()),
        "scenario": _scenario_of(claim, rows, rollouts),
        "episodes": episodes_run if claim.source == "training" else None,
        "cap": cap,
        "verdict": v,
        "reason": tie + why,
    }


def evaluate_claims(
    training: pd.DataFrame | None,
    rollouts: pd.DataFrame | None,
    claims: Sequence[Claim] = CLAIMS,
    min_seeds: int = MIN_SEEDS,
    n_boot: int = N_BOOT,
    iterations: int = ITERATIONS,
) -> pd.DataFrame:
    """The claims table: one row per claim (``iterations``: the replication's cap)."""
    return pd.DataFrame(
        [evaluate_claim(c, training, rollouts, min_seeds, n_boot, iterations) for c in claims]
    )
