"""The authors' one run as a draw of each world: many seeds of their DQN recipes, and how
often a seed does what the paper (or their log) says.

The authors trained once. Whether their log, or a claim about their DQN, is what a world
typically gives or a lucky draw is a question of rates over seeds: :data:`RECIPES` are the
two DQN recipes the paper trains (the notebook's 2 x 40, gamma 0.9, alpha 0.7 of Fig. 7;
Fig. 6's 2 x 20, gamma 0.999, alpha 0.65), each run over :data:`SEEDS` (at least
:data:`replication.paper.match.MIN_SEEDS`) in every scenario variant for the first
:data:`EARLY_EPISODES` episodes (what the early-log fingerprints and the claims with a
horizon of 200 episodes need), and over the full 1500 episodes in the headline scenario.
:func:`draw_rates` counts, per claim, the seeds that satisfy it, with a Wilson interval.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from replication.analysis.stats import wilson
from replication.paper import match
from replication.paper.claims import CLAIMS, Claim
from replication.paper.experiments import specs as setting_specs
from replication.paper.settings import DQN_RUN1, DQN_RUN2, EPISODES, Setting
from replication.paper.verdicts import per_seed_values
from replication.runs.spec import RunSpec
from replication.runs.sweep import run_sweep
from replication.world import scenarios

#: The DQN recipes whose logs and claims are judged over many seeds: label -> setting.
RECIPES: dict[str, Setting] = {
    "2x40": DQN_RUN2.but(alphas=(0.7,)),  # the authors' notebook (its log), Fig. 7
    "2x20": DQN_RUN1.but(alphas=(0.65,)),  # Fig. 6's claimed alpha
}
#: Seeds of every draw: at least match.MIN_SEEDS.
SEEDS: tuple[int, ...] = tuple(range(30))
#: Episodes of the early runs (the early-log fingerprints; claims with horizon <= 200).
EARLY_EPISODES = 200
#: Extra physics steps of an iteration whose action the network computed, swept: the
#: authors' notebook calls Keras' ``model.predict`` while physics runs (cell 28), and their
#: output does not record how long it took (0: as every other iteration).
NETWORK_LATENCIES: tuple[int, ...] = (0, 2, 5, 10)


def latency_variants(
    base: str = "gazebo", extra: Sequence[int] = NETWORK_LATENCIES
) -> dict[str, tuple[str, dict[str, Any]]]:
    """``base`` with its network iterations lasting ``k`` physics steps more than the
    others (the pre-fill's histogram shifted by k), for each k: variant label ->
    (scenario, overrides); k = 0 is ``base`` itself."""
    shares = scenarios.get(base).steps_per_iteration
    out: dict[str, tuple[str, dict[str, Any]]] = {}
    for k in extra:
        if k == 0:
            out[base] = (base, {})
        else:
            over = {"network_steps_per_iteration": (0.0,) * k + tuple(shares)}
            out[f"{base}, network iterations +{k} steps"] = (base, over)
    return out


def draw_specs(
    variants: Mapping[str, tuple[str, dict[str, Any]]],
    seeds: Sequence[int],
    episodes: int,
    iterations: int,
    recipes: Mapping[str, Setting] = RECIPES,
) -> list[tuple[RunSpec, str, str]]:
    """Every recipe in every variant: ``(spec, recipe, variant)``."""
    out = []
    for variant, (scenario, over) in variants.items():
        for recipe, setting in recipes.items():
            for s in setting_specs(setting, scenario, seeds, episodes, iterations, overrides=over):
                out.append((s, recipe, variant))
    return out


def run_draws(
    variants: Mapping[str, tuple[str, dict[str, Any]]],
    seeds: Sequence[int],
    episodes: int,
    iterations: int,
    recipes: Mapping[str, Setting] = RECIPES,
    **sweep_kwargs,
) -> pd.DataFrame:
    """The runs of :func:`draw_specs` (cached), as one tidy table with ``recipe`` and
    ``variant`` columns first (a run serving two variants keeps a copy of its rows per
    variant)."""
    triples = draw_specs(variants, seeds, episodes, iterations, recipes)
    done = run_sweep([s for s, _, _ in triples], **sweep_kwargs)
    frames = []
    for spec, recipe, variant in triples:
        t = done[done["key"] == spec.key].reset_index(drop=True)
        t.insert(0, "variant", variant)
        t.insert(0, "recipe", recipe)
        frames.append(t)
    return pd.concat(frames, ignore_index=True)


def log_values(draws: pd.DataFrame, iterations: int) -> pd.DataFrame:
    """Per variant, recipe and seed, the log fingerprints (:func:`replication.paper.match.log_values`)."""
    frames = [
        match.log_values(variant, recipe, match.log_lengths(g), iterations)
        for (variant, recipe), g in draws.groupby(["variant", "recipe"], sort=False)
    ]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


#: The columns of :func:`draw_rates` (also when no claim could be counted).
RATE_COLUMNS = (
    "variant",
    "id",
    "claim",
    "episodes",
    "seeds",
    "satisfy",
    "rate",
    "wilson_lo",
    "wilson_hi",
)


def draw_rates(
    draws: pd.DataFrame,
    claims: Sequence[Claim] = CLAIMS,
    iterations: int = 2000,
) -> pd.DataFrame:
    """Per variant and claim: how many seeds satisfy the claim, of how many, with a Wilson
    95 % interval: the probability that one run of the authors' recipe in that world does
    what the claim says. Only the D and N claims (one recipe's runs, no comparison of two),
    and only where the runs are as long as the claim needs (its horizon; the whole 1500
    episodes for a claim without one)."""
    rows = []
    for variant, g in draws.groupby("variant", sort=False):
        episodes = int(g.groupby("key")["episode"].max().min()) + 1
        for c in claims:
            wanted = c.horizon or EPISODES
            if c.source != "training" or c.compare is not None or c.id[0] not in "DN":
                continue
            if episodes < wanted:
                continue
            values = per_seed_values(c, g, iterations)
            k, n = sum(c.target.contains(v) for v, _ in values.values()), len(values)
            if not n:
                continue
            lo, hi = wilson(k, n)
            rows.append(
                {
                    "variant": variant,
                    "id": c.id,
                    "claim": c.text,
                    "episodes": episodes,
                    "seeds": n,
                    "satisfy": k,
                    "rate": k / n,
                    "wilson_lo": lo,
                    "wilson_hi": hi,
                }
            )
    return pd.DataFrame(rows, columns=list(RATE_COLUMNS))
