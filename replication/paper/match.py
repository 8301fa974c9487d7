"""The match to the authors' own output: each fingerprint of their printed output beside
each scenario's, by a rule that can fail.

The authors' notebook printed two records of the world it ran in (:mod:`replication.authors`):
the replay memory after a 1000-step random pre-fill that never reset, and the training
log of their DQN (2 x 40 ReLU, gamma 0.9, alpha 0.7). :mod:`replication.evidence` measures
the same fingerprints on any trace or log; here each scenario variant gets, per seed, its
own pre-fill (:func:`replication.evidence.simulate_prefill`) and its runs of a DQN recipe
(the authors' 2 x 40, and the paper's 2 x 20 of Fig. 6), and :func:`match_table` puts them
beside the authors' values.

The rule (:func:`match_verdict`): the authors ran one seed, so the question is whether
their value is a plausible draw from the scenario. It *matches* if it lies within the
central 95 % of the scenario's per-seed values (:func:`replication.analysis.stats.central_range`:
no widening; it does not loosen as seeds are added); it *differs* otherwise; with fewer
than :data:`MIN_SEEDS` seeds the verdict is *inconclusive*. A value not seen within a run
(no full episode yet) is censored: it sorts above every finite value, never as a number.
Beside the verdict, the authors' percentile among the seeds (mid-rank).

Each fingerprint is labelled per scenario: *in-sample* when the scenario has a field set
from that very statistic of the authors' output (:data:`FITTED`), else *out-of-sample*;
the headline counts out-of-sample fingerprints only. A fingerprint is *discriminating*
when some other registered scenario fails it. The log is also judged jointly
(:func:`joint_log_match`): the share of seeds whose log is like the authors' on every log
fingerprint at once (:data:`LOG_WINDOWS`), with a Wilson interval: the probability of a
log like theirs in that world.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from replication import evidence
from replication.analysis.stats import central_range, percentile_of, wilson
from replication.validation import ReplicationError, fail, unknown
from replication.world import scenarios

#: The least number of seeds a verdict needs; a headline fingerprint needs this many.
MIN_SEEDS = 30
MATCH_VERDICTS = ("matches", "differs", "inconclusive")


class MatchError(ReplicationError):
    """A bad setting of the match (a fingerprint name, a seed count)."""

    what = "match setting"


@dataclass(frozen=True)
class Fingerprint:
    """One statistic of the authors' printed output."""

    source: str
    """``prefill`` (the 1000-iteration random walk) or ``log`` (the DQN's episodes)."""
    what: str
    episodes: int = 0
    """Training episodes a log needs for it (0 for the pre-fill)."""


#: Each fingerprint: where it is measured and what it is. The early log ones need the
#: first 200 episodes (300 for the claims' draws), the last one the full 1500.
FINGERPRINTS: dict[str, Fingerprint] = {
    "quantum": Fingerprint("prefill", "per-step change of quaternion y"),
    "quantised": Fingerprint("prefill", "share of transitions that are whole numbers of steps"),
    "mean_steps": Fingerprint("prefill", "physics steps per iteration, mean"),
    "steps_1": Fingerprint("prefill", "share of iterations of 1 physics step"),
    "steps_2": Fingerprint("prefill", "share of iterations of 2 physics steps"),
    "reversal_spacing": Fingerprint("prefill", "physics steps between reversals, median"),
    "reversals_per_1000": Fingerprint("prefill", "reversals of direction per 1000 iterations"),
    "pitch_range_deg": Fingerprint("prefill", "true pitch range of the walk, degrees"),
    "zero_share_first50": Fingerprint("log", "share of zero-reward episodes, first 50", 50),
    "early_median_length": Fingerprint(
        "log", "median length of the first 12 non-zero episodes", 50
    ),
    "first_full_real": Fingerprint("log", "first full episode, counted in non-zero episodes", 200),
    "rise_episodes": Fingerprint("log", "partial episodes (> 600) before the first full", 200),
    "full_share_45_200": Fingerprint("log", "share of full episodes, episodes 45-199", 200),
    "full_share_last100": Fingerprint("log", "share of full episodes, the last 100", 1500),
}
LOG_FINGERPRINTS = tuple(k for k, f in FINGERPRINTS.items() if f.source == "log")
#: The log fingerprints the early-log runs measure (all but the full-length one).
EARLY_LOG = tuple(k for k in LOG_FINGERPRINTS if FINGERPRINTS[k].episodes <= 300)

#: In-sample fingerprints: the scenario field set from that statistic of the authors'
#: output, and the value it was set to. A variant whose field still has that value was
#: fitted to the fingerprint; one that changed it (an ablation) or never had it was not.
FITTED: dict[str, tuple[str, Any]] = {
    "mean_steps": ("steps_per_iteration", scenarios.GAZEBO.steps_per_iteration),
    "steps_1": ("steps_per_iteration", scenarios.GAZEBO.steps_per_iteration),
    "steps_2": ("steps_per_iteration", scenarios.GAZEBO.steps_per_iteration),
    "zero_share_first50": ("stale_first_reading", scenarios.GAZEBO.stale_first_reading),
}

#: What makes one seed's log "like the authors'" on each log fingerprint, for the joint
#: judgement (:func:`joint_log_match`): a window around the authors' value, stated here
#: once. Shares within 0.1 (a binomial s.d. of a 50-episode share near 0.4 is 0.07),
#: counts and lengths within a factor of 2 (the log is one draw; these are its order of
#: magnitude), the late share at least 0.9 (the authors': 0.95 and 0.98).
LOG_WINDOWS: dict[str, tuple[str, float]] = {
    "zero_share_first50": ("within", 0.10),
    "early_median_length": ("factor", 2.0),
    "first_full_real": ("factor", 2.0),
    "rise_episodes": ("factor", 2.0),
    "full_share_45_200": ("at_least", 0.90),
    "full_share_last100": ("at_least", 0.90),
}


def check_names(names: Sequence[str], field: str = "fingerprints") -> None:
    """Refuses an unknown fingerprint name, naming the allowed ones."""
    bad = [n for n in names if n not in FINGERPRINTS]
    if bad:
        unknown(MatchError, field.rstrip("s"), bad, FINGERPRINTS)


def check_seeds(seeds: Sequence[int], field: str = "seeds") -> None:
    """A headline fingerprint needs at least :data:`MIN_SEEDS` seeds (refused before any
    compute, naming the field)."""
    if len(set(seeds)) < MIN_SEEDS:
        fail(MatchError, field, f"{len(set(seeds))} seeds", f"at least {MIN_SEEDS} distinct seeds")


def match_verdict(authors_value: float, values: Sequence[float], min_seeds: int = MIN_SEEDS) -> str:
    """The rule of the module docstring for one fingerprint of one scenario."""
    v = [x for x in values if not math.isnan(x)]
    if len(v) < min_seeds or math.isnan(authors_value):
        return "inconclusive"
    lo, hi = central_range(v)
    return "matches" if lo <= authors_value <= hi else "differs"


def in_sample(name: str, scenario: scenarios.Scenario) -> bool:
    """True if ``scenario`` has a field set from this fingerprint of the authors' output."""
    if name not in FITTED:
        return False
    field, value = FITTED[name]
    return getattr(scenario, field) == value


def like_authors(name: str, value: float, authors_value: float) -> bool:
    """One seed's value is like the authors' on a log fingerprint (:data:`LOG_WINDOWS`)."""
    kind, width = LOG_WINDOWS[name]
    if math.isnan(value):
        return False
    if kind == "within":
        return abs(value - authors_value) <= width
    if kind == "at_least":
        return value >= width
    if math.isinf(value):  # censored: not seen within the run
        return False
    return authors_value / width <= value <= authors_value * width


def log_lengths(runs: pd.DataFrame) -> dict[int, np.ndarray]:
    """Seed -> the length of each episode, in order, of one configuration's runs."""
    return {
        int(seed): run.sort_values("episode")["length"].to_numpy()
        for seed, run in runs.groupby("seed", sort=True)
    }


def prefill_values(
    variant: str, scenario: str, overrides: Mapping[str, Any], seeds: Sequence[int]
) -> pd.DataFrame:
    """Per seed, the pre-fill fingerprints of one scenario variant: ``variant``, ``seed``
    and a column per pre-fill fingerprint."""
    sc = scenarios.get(scenario, **overrides)
    rows = [
        {
            "variant": variant,
            "seed": int(s),
            **evidence.prefill_fingerprints(evidence.simulate_prefill(sc, int(s))),
        }
        for s in seeds
    ]
    return pd.DataFrame(rows)


def log_values(
    variant: str, recipe: str, lengths: Mapping[int, np.ndarray], cap: int
) -> pd.DataFrame:
    """Per seed, the log fingerprints of one variant's runs of one recipe: ``variant``,
    ``recipe``, ``seed``, ``episodes`` (the log's length) and a column per log fingerprint
    (NaN where the log is too short for it)."""
    rows = []
    for seed, n in sorted(lengths.items()):
        fp = evidence.log_fingerprints(n, cap=cap)
        row = {"variant": variant, "recipe": recipe, "seed": int(seed), "episodes": len(n)}
        row.update(
            {
                k: (fp[k] if len(n) >= FINGERPRINTS[k].episodes else math.nan)
                for k in LOG_FINGERPRINTS
            }
        )
        rows.append(row)
    return pd.DataFrame(rows)


def _row(name: str, variant: str, recipe: str, values: np.ndarray, sc, authors: dict) -> dict:
    a = authors[name]
    lo, hi = central_range(values)
    finite = values[np.isfinite(values)]
    return {
        "fingerprint": name,
        "what": FINGERPRINTS[name].what,
        "source": FINGERPRINTS[name].source,
        "recipe": recipe,
        "variant": variant,
        "sample": "in-sample" if in_sample(name, sc) else "out-of-sample",
        "authors": a,
        "seeds": int(np.sum(~np.isnan(values))),
        "median": float(np.median(values[~np.isnan(values)]))
        if np.any(~np.isnan(values))
        else math.nan,
        "censored": int(np.sum(np.isinf(values))),
        "lo": lo,
        "hi": hi,
        "finite_max": float(finite.max()) if len(finite) else math.nan,
        "percentile": percentile_of(a, values),
        "verdict": match_verdict(a, values),
    }


def match_table(
    prefill: pd.DataFrame, logs: pd.DataFrame, variants: Mapping[str, tuple[str, dict]]
) -> pd.DataFrame:
    """One row per fingerprint, variant (and recipe, for the log): the authors' value, the
    seeds' median and central 95 % range, the authors' percentile, in/out-of-sample, the
    verdict; then, per fingerprint, which registered scenarios fail it.

    Args:
        prefill: :func:`prefill_values` rows; logs: :func:`log_values` rows.
        variants: variant label -> (scenario, overrides) (to label in/out-of-sample).
    """
    authors = evidence.authors_fingerprints()
    rows = []
    for variant, (scenario, over) in variants.items():
        sc = scenarios.get(scenario, **over)
        p = prefill[prefill["variant"] == variant]
        for name, fp in FINGERPRINTS.items():
            if fp.source == "prefill" and len(p):
                rows.append(_row(name, variant, "", p[name].to_numpy(dtype=float), sc, authors))
            elif fp.source == "log":
                for recipe, g in logs[logs["variant"] == variant].groupby("recipe", sort=False):
                    rows.append(
                        _row(name, variant, recipe, g[name].to_numpy(dtype=float), sc, authors)
                    )
    table = pd.DataFrame(rows)
    return _discrimination(table)


def _discrimination(table: pd.DataFrame) -> pd.DataFrame:
    """Adds ``failed_by``: the registered scenarios whose verdict on the same fingerprint
    (and recipe) is *differs*."""
    registered = set(scenarios.names())
    reg = table[table["variant"].isin(registered) & (table["verdict"] == "differs")]
    failing = reg.groupby(["fingerprint", "recipe"])["variant"].apply(lambda s: ", ".join(s))
    table["failed_by"] = [
        failing.get((f, r), "") for f, r in zip(table["fingerprint"], table["recipe"], strict=True)
    ]
    return table


def discriminating(table: pd.DataFrame, variant: str) -> pd.Series:
    """Per row of ``variant``: True if a registered scenario other than it fails the
    fingerprint."""
    rows = table[table["variant"] == variant]
    return rows["failed_by"].map(lambda s: bool([x for x in s.split(", ") if x and x != variant]))


def headline(table: pd.DataFrame, variant: str = "gazebo", recipe: str = "2x40") -> dict[str, Any]:
    """The headline count: out-of-sample fingerprints of ``variant`` (the log's of its
    ``recipe``) matched, how many of them discriminating, and the in-sample ones apart."""
    rows = table[(table["variant"] == variant) & (table["recipe"].isin(["", recipe]))]
    disc = discriminating(table, variant).reindex(rows.index)
    out = rows[rows["sample"] == "out-of-sample"]
    return {
        "variant": variant,
        "recipe": recipe,
        "out_of_sample": int(len(out)),
        "matched": int((out["verdict"] == "matches").sum()),
        "matched_discriminating": int(((out["verdict"] == "matches") & disc[out.index]).sum()),
        "differs": sorted(out.loc[out["verdict"] == "differs", "fingerprint"]),
        "inconclusive": sorted(out.loc[out["verdict"] == "inconclusive", "fingerprint"]),
        "in_sample": sorted(rows.loc[rows["sample"] == "in-sample", "fingerprint"]),
    }


def joint_log_match(logs: pd.DataFrame, fingerprints: Sequence[str] = EARLY_LOG) -> pd.DataFrame:
    """Per variant and recipe: how many seeds' logs are like the authors' on every one of
    ``fingerprints`` at once (:func:`like_authors`), of how many, with a Wilson 95 %
    interval of that probability. A seed is one draw: a log table that holds a seed twice
    for one variant and recipe (e.g. a run's 200-episode prefix beside its full log) is
    refused, since its count would say more seeds than were drawn.

    Raises:
        MatchError: an unknown fingerprint name, or a seed twice in one variant and recipe.
    """
    check_names(fingerprints)
    if "seed" in logs and logs.duplicated(["variant", "recipe", "seed"]).any():
        twice = logs[logs.duplicated(["variant", "recipe", "seed"], keep=False)]
        first = twice.iloc[0]
        fail(
            MatchError,
            "logs",
            f"seed {int(first['seed'])} twice in {first['variant']} / {first['recipe']}",
            "one log per seed, variant and recipe",
        )
    authors = evidence.authors_fingerprints()
    rows = []
    for (variant, recipe), g in logs.groupby(["variant", "recipe"], sort=False):
        g = g.dropna(subset=list(fingerprints))
        like = np.ones(len(g), dtype=bool)
        for name in fingerprints:
            like &= np.array([like_authors(name, v, authors[name]) for v in g[name]], dtype=bool)
        k, n = int(like.sum()), int(len(g))
        lo, hi = wilson(k, n)
        rows.append(
            {
                "variant": variant,
                "recipe": recipe,
                "like": k,
                "seeds": n,
                "rate": k / n if n else math.nan,
                "wilson_lo": lo,
                "wilson_hi": hi,
            }
        )
    return pd.DataFrame(rows)


def match_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Per variant and recipe: how many fingerprints match, differ, are inconclusive."""
    counts = table.pivot_table(
        index=["variant", "recipe"],
        columns="verdict",
        values="fingerprint",
        aggfunc="count",
        sort=False,
    )
    return counts.reindex(columns=list(MATCH_VERDICTS), fill_value=0).fillna(0).astype(int)
