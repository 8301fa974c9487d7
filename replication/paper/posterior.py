"""What an ABC-SMC posterior (:mod:`replication.paper.inference`) says: intervals, the
torque check, and the posterior predictive of every statistic.

* :func:`summary` -- per parameter the posterior median and the central 95 % credible
  interval (weighted quantiles of the particles), beside its prior and the value the
  registered ``gazebo`` uses; the torque's interval is checked against the ROS 1
  diff-drive plugin's ``wheelTorque`` default (5 N m), which nothing was fitted to;
* :func:`predictive` -- for draws from the posterior (by weight), every statistic
  simulated afresh, and per statistic the authors' percentile among the draws (mid-rank
  for ties): a held-out statistic whose authors' value lies in the tails is one the
  fitted world does not predict.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from replication.paper import abc_sampling, inference
from replication.paper.inference import CREDIBLE, HELD_OUT, IN_SAMPLE, PARAMETERS, Posterior
from replication.validation import SEED, Integer

#: The tails of the central credible interval.
TAILS = ((1.0 - CREDIBLE) / 2.0, 1.0 - (1.0 - CREDIBLE) / 2.0)
#: The value each parameter's interval is checked against (a check, not a fit).
CHECKS: dict[str, float] = {"torque": inference.TORQUE_CHECK}


def weighted_quantile(values, weights, q) -> np.ndarray:
    """Quantiles ``q`` of weighted values: the weighted empirical distribution with each
    value at the middle of its weight (linear between), so equal weights give the
    midpoint rule (the median of 1, 2, 3, 4 is 2.5)."""
    v = np.asarray(values, dtype=float)
    w = np.asarray(weights, dtype=float)
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order]
    at = (np.cumsum(w) - 0.5 * w) / w.sum()
    return np.interp(q, at, v)


def summary(post: Posterior) -> pd.DataFrame:
    """Per parameter: posterior median, credible interval, prior, registered value and
    the check (``check_value``, ``check_inside``) where :data:`CHECKS` has one."""
    reg = inference.registered(post.base)
    units = {u.name: u.unit for u in inference.UNKNOWNS}
    w = post.particles["weight"]
    rows = []
    for p in PARAMETERS:
        med, lo, hi = weighted_quantile(post.particles[p], w, [0.5, *TAILS])
        prior_lo, prior_hi = post.priors[p]
        check = CHECKS.get(p, np.nan)
        rows.append(
            {
                "parameter": p,
                "unit": units[p],
                "median": med,
                "ci_lo": lo,
                "ci_hi": hi,
                "prior_lo": prior_lo,
                "prior_hi": prior_hi,
                "ci_share_of_prior": (hi - lo) / (prior_hi - prior_lo),
                "registered": reg[p],
                "check_value": check,
                "check_inside": bool(lo <= check <= hi) if np.isfinite(check) else pd.NA,
            }
        )
    return pd.DataFrame(rows)


def percentile(value: float, draws) -> float:
    """The percentile of ``value`` among ``draws`` (NaNs left out), ties at mid-rank:
    ``100 (below + equal / 2) / n``; NaN without draws."""
    d = np.asarray(draws, dtype=float)
    d = d[~np.isnan(d)]
    if d.size == 0:
        return np.nan
    return float(100.0 * ((d < value).sum() + 0.5 * (d == value).sum()) / d.size)


def draw_parameters(post: Posterior, draws: int, seed: int) -> pd.DataFrame:
    """``draws`` particles drawn by weight, with replacement, from ``seed``."""
    Integer(lo=1).check("draws", draws, inference.InferenceError)
    SEED.check("seed", seed, inference.InferenceError)
    rng = np.random.default_rng(seed)
    w = post.particles["weight"].to_numpy()
    picked = rng.choice(len(w), size=draws, p=w / w.sum())
    return post.particles.iloc[picked][list(PARAMETERS)].reset_index(drop=True)


def predictive(
    post: Posterior,
    draws: int,
    seed: int = 0,
    failures: int = inference.LOG_FAILURES,
    observed: Mapping[str, float] | None = None,
    workers: int | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The posterior predictive: every statistic for ``draws`` posterior draws.

    Draw ``k`` is simulated with its own seed (from ``seed`` and ``k``), on the same
    executors as the inference.

    Returns:
        ``(table, values)``: per statistic its ``kind`` (``in-sample`` or ``held-out``),
        the authors' value, the predictive median and central interval, and the
        authors' ``percentile``; and the draws (parameters and statistics, one row each).
    """
    obs = inference.observed() if observed is None else dict(observed)
    params = draw_parameters(post, draws, seed)
    seeds = [abc_sampling.evaluation_seed(seed, 0, k) for k in range(draws)]
    args = [
        (row, s, failures, post.base)
        for row, s in zip(params.to_dict("records"), seeds, strict=True)
    ]
    with abc_sampling.executor(workers) as (pool, n):
        sims = abc_sampling.run_all(pool, n, inference.simulate, args)
    values = pd.concat([params, pd.DataFrame(sims)], axis=1)
    rows = []
    for kind, names in (("in-sample", IN_SAMPLE), ("held-out", HELD_OUT)):
        for s, what in names.items():
            x = values[s].to_numpy(dtype=float)
            med, lo, hi = np.nanquantile(x, [0.5, *TAILS]) if np.isfinite(x).any() else [np.nan] * 3
            rows.append(
                {
                    "statistic": s,
                    "kind": kind,
                    "what": what,
                    "authors": obs[s],
                    "median": med,
                    "lo": lo,
                    "hi": hi,
                    "percentile": percentile(obs[s], x),
                    "draws": int(np.isfinite(x).sum()),
                }
            )
    return pd.DataFrame(rows), values
