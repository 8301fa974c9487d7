"""The match to the authors' own output: each fingerprint of their printed output beside
each scenario's, with a verdict by a stated rule.

The authors' notebook printed two records of the world it ran in (:mod:`replication.authors`):
the replay memory after a 1000-step random pre-fill that never reset, and the training
log of their DQN (2 x 40 ReLU, gamma 0.9, alpha 0.7). :mod:`replication.evidence` measures
the same fingerprints on any trace or log; here each scenario variant gets its own
pre-fill per seed (:func:`replication.evidence.simulate_prefill`) and its runs of the
authors' DQN configuration, and :func:`match_table` puts them beside the authors' values.

The rule (:func:`match_verdict`): the authors ran one seed, so the question is whether
their value is a plausible draw from the scenario. A scenario *matches* a fingerprint if
the authors' value lies within the range of its per-seed values, widened on each side by
:data:`MATCH_TOLERANCE` of the authors' value; it *differs* otherwise; with fewer than
:data:`MATCH_MIN_SEEDS` seeds the verdict is *inconclusive*. With 5 seeds the range is
about a 2-in-3 prediction interval for one more seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication import evidence, files, paths
from replication.analysis.stats import bootstrap
from replication.paper import experiments
from replication.world import scenarios

#: Each fingerprint: (where it is measured, what it is). ``prefill``: on a 1000-iteration
#: random walk without reset; ``log``: on the episodes of the authors' DQN configuration.
FINGERPRINTS: dict[str, tuple[str, str]] = {
    "quantum": ("prefill", "per-step change of quaternion y"),
    "quantised": ("prefill", "share of transitions that are whole numbers of steps"),
    "mean_steps": ("prefill", "physics steps per iteration, mean"),
    "steps_1": ("prefill", "share of iterations of 1 physics step"),
    "steps_2": ("prefill", "share of iterations of 2 physics steps"),
    "reversal_spacing": ("prefill", "physics steps between reversals of direction, median"),
    "reversals_per_1000": ("prefill", "reversals of direction per 1000 iterations"),
    "pitch_range_deg": ("prefill", "true pitch range of the 1000-iteration walk, degrees"),
    "zero_share_first50": ("log", "share of zero-reward episodes among the first 50"),
    "early_median_length": ("log", "median length of the first 12 non-zero episodes"),
    "first_full_real": ("log", "first full episode, counted in non-zero episodes"),
    "full_share_from_45": ("log", "share of full episodes from episode 45 on"),
    "full_share_last100": ("log", "share of full episodes in the last 100"),
}
#: Relative widening of a scenario's per-seed range (see the module docstring).
MATCH_TOLERANCE = 0.15
#: Fewer seeds than this: inconclusive.
MATCH_MIN_SEEDS = 3
MATCH_VERDICTS = ("matches", "differs", "inconclusive")


def match_verdict(authors_value: float, values: Sequence[float]) -> str:
    """The rule of the module docstring for one fingerprint of one scenario."""
    v = np.asarray([x for x in values if not math.isnan(x)], dtype=float)
    if len(v) < MATCH_MIN_SEEDS or math.isnan(authors_value):
        return "inconclusive"
    lo, hi = float(v.min()), float(v.max())
    if math.isinf(authors_value):
        return "matches" if lo <= authors_value <= hi else "differs"
    slack = MATCH_TOLERANCE * abs(authors_value)
    return "matches" if lo - slack <= authors_value <= hi + slack else "differs"


def log_lengths(runs: pd.DataFrame) -> dict[int, np.ndarray]:
    """Seed -> the length of each episode, in order, of one configuration's runs."""
    return {
        int(seed): run.sort_values("episode")["length"].to_numpy()
        for seed, run in runs.groupby("seed", sort=True)
    }


def fingerprint_values(
    variant: str,
    scenario: str,
    overrides: Mapping[str, Any],
    seeds: Sequence[int],
    lengths: Mapping[int, np.ndarray] | None = None,
) -> pd.DataFrame:
    """Per seed, every fingerprint of one scenario variant.

    Args:
        variant: its label (e.g. ``gazebo, velocity_reset+servo_gain as paper``).
        scenario, overrides: the scenario it is.
        seeds: the pre-fill seeds (also the keys looked up in ``lengths``).
        lengths: seed -> episode lengths of its runs of the authors' DQN configuration
            (:func:`log_lengths`); None leaves the log fingerprints NaN.

    Returns:
        One row per seed: ``variant``, ``seed`` and a column per :data:`FINGERPRINTS`.
    """
    sc = scenarios.get(scenario, **overrides)
    rows = []
    for seed in seeds:
        row: dict[str, Any] = {"variant": variant, "seed": int(seed)}
        row.update(evidence.prefill_fingerprints(evidence.simulate_prefill(sc, int(seed))))
        if lengths is not None and int(seed) in lengths:
            row.update(evidence.log_fingerprints(lengths[int(seed)], cap=sc.max_iterations))
        rows.append(row)
    return pd.DataFrame(rows).reindex(columns=["variant", "seed", *FINGERPRINTS])


def match_table(values: pd.DataFrame) -> pd.DataFrame:
    """One row per fingerprint and variant: the authors' value, the variant's per-seed
    mean with a 95 % bootstrap interval, its range, and the verdict.

    Args:
        values: :func:`fingerprint_values` rows of one or more variants.
    """
    authors = evidence.authors_fingerprints()
    rows = []
    for name, (source, what) in FINGERPRINTS.items():
        for variant, g in values.groupby("variant", sort=False):
            v = g[name].to_numpy(dtype=float)
            v = v[~np.isnan(v)]
            mean, lo, hi = bootstrap(v)
            rows.append(
                {
                    "fingerprint": name,
                    "what": what,
                    "source": source,
                    "authors": authors[name],
                    "variant": variant,
                    "mean": mean,
                    "ci_lo": lo,
                    "ci_hi": hi,
                    "min": float(v.min()) if len(v) else math.nan,
                    "max": float(v.max()) if len(v) else math.nan,
                    "seeds": int(len(v)),
                    "verdict": match_verdict(authors[name], v),
                }
            )
    return pd.DataFrame(rows)


def match_counts(table: pd.DataFrame) -> pd.DataFrame:
    """Per variant: how many fingerprints match, differ, are inconclusive."""
    counts = table.pivot_table(
        index="variant", columns="verdict", values="fingerprint", aggfunc="count", sort=False
    )
    return counts.reindex(columns=list(MATCH_VERDICTS), fill_value=0).fillna(0).astype(int)


def values_path() -> Path:
    """Where notebook 06 writes the per-seed fingerprints: ``data/06_match_values.parquet``."""
    return paths.data() / "06_match_values.parquet"


def _settings(names, bases, seeds, episodes, iterations) -> dict[str, Any]:
    return {
        "scenarios": list(names),
        "bases": list(bases),
        "seeds": [int(s) for s in seeds],
        "episodes": int(episodes),
        "iterations": int(iterations),
    }


def run_match(
    names: Sequence[str],
    bases: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int,
) -> pd.DataFrame:
    """Every variant's fingerprints (:func:`fingerprint_values`), written to
    :func:`values_path` with the settings they were made with; the DQN runs come from the
    run store (notebook 05's), trained if missing.

    Args:
        names: registered scenarios (empty: all); bases: scenarios whose ablation variants
            are matched too (:func:`replication.paper.experiments.scenario_variants`).
    """
    log = experiments.LOG_LEARNER
    runs = experiments.run_scenarios(
        names,
        seeds,
        episodes,
        iterations,
        bases=bases,
        learners={log: experiments.SCENARIO_LEARNERS[log]},
    )
    frames = []
    for variant, (sc, over) in experiments.scenario_variants(names, bases).items():
        lengths = log_lengths(runs[runs["variant"] == variant])
        over = {**over, "max_iterations": int(iterations)}
        frames.append(fingerprint_values(variant, sc, over, seeds, lengths))
    values = pd.concat(frames, ignore_index=True)
    values.attrs = _settings(names, bases, seeds, episodes, iterations)
    files.write_table(values, values_path())
    return values


def match_values(
    names: Sequence[str],
    bases: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int,
) -> pd.DataFrame:
    """The fingerprints notebook 06 wrote for exactly these settings, else :func:`run_match`."""
    path = values_path()
    wanted = _settings(names, bases, seeds, episodes, iterations)
    if path.is_file():
        values = pd.read_parquet(path)
        if values.attrs == wanted:
            return values
    return run_match(names, bases, seeds, episodes, iterations)
