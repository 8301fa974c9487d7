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
    fn = MEASURES[claim.measure][0]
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
    mean, lo, hi = bootstrap(finite_or_inf, n_boot=n_boot)
    cap = (
        int(rows["max_iterations"].iloc[0])
        if "max_iterations" in rows.columns and len(rows)
        else ITERATIONS
    )
    target = claim.target.scaled(cap / ITERATIONS) if claim.scale_with_cap else claim.target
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
        "per_seed": ", ".join(f"{s}: {fmt(x)}" for s, (x, _) in values.items()),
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
