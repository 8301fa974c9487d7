"""The world's unknowns, inferred: ABC-SMC on the authors' printed output.

The ``gazebo`` scenario fixes five things the authors' code does not state: the wheel
torque limit, the diff-drive's command hold, how many 1 ms physics steps an iteration of
their ROS loop spanned, how often the first reading after a paused reset was stale, and
the spread of the initial tilt. Here they are inferred instead, likelihood-free: a
simulator (:func:`simulate`: the notebook's pre-fill and a random-policy training log, in
one session of the Gazebo world) maps parameters to summary statistics, and pyabc's
ABC-SMC (:func:`run`) keeps the parameters whose in-sample statistics come close to the
authors'. The held-out statistics are never fitted; the posterior predicts them
(:func:`replication.paper.posterior.predictive`), and the authors' percentile among the
predictions is the check.

Why pyabc and not sbi: ABC-SMC is transparent (each generation a weighted population
accepted within a stated tolerance of a stated distance; nothing is learned but the
proposal), needs no neural density estimator to train and judge, works on a handful of
statistics and a few thousand simulations, and pyabc runs its simulations on a Dask
cluster (``DASK_SCHEDULER``) as well as locally (:mod:`replication.paper.abc_sampling`).
sbi's neural posteriors would need torch training whose fit is itself a question, on a
simulator too slow for its usual simulation budgets here.

Each unknown, its prior and its source is :data:`UNKNOWNS`; every other field is the
registered ``gazebo`` scenario's. The statistics are :data:`IN_SAMPLE` (fitted) and
:data:`HELD_OUT` (predicted only). pyabc's database lives in a temporary directory and
is deleted; the posterior leaves as a table (particles and weights).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyabc

from replication import authors, env, evidence
from replication.paper import abc_sampling, settings
from replication.paper.latency import STEP_MS, latency_histogram
from replication.validation import (
    SEED,
    Integer,
    Number,
    ReplicationError,
    fail,
    is_number,
    unknown,
)
from replication.world import scenarios


class InferenceError(ReplicationError):
    """A bad setting of the inference: a prior, a statistic, a budget."""

    what = "inference setting"


@dataclass(frozen=True)
class Unknown:
    """One unknown of the world, its uniform prior and where each number comes from."""

    name: str
    """The parameter's name in the posterior."""
    lo: float
    hi: float
    """The prior: uniform on ``[lo, hi]``."""
    unit: str
    domain: Number
    """Where a prior bound may lie (the scenario field's own range)."""
    source: str
    """Why this prior."""


#: The unknowns, in the posterior's column order.
UNKNOWNS: tuple[Unknown, ...] = (
    Unknown(
        "torque", 2.0, 12.0, "N m", Number(0.0, 1e3, lo_open=True),
        "scenario torque_limit: from well below the ROS 1 diff-drive's wheelTorque default "
        "(5) to above the URDF's <torque>10</torque>, which that plugin does not read",
    ),
    Unknown(
        "hold", 0.0, 0.2, "s", Number(0.0, 10.0),
        "scenario command_hold, rounded to whole 1 ms steps: from none to two periods of "
        "the diff-drive's updateRate 10 Hz (0.1 s)",
    ),
    Unknown(
        "latency_mean", 0.5, 4.0, "ms", Number(0.0, 100.0, lo_open=True),
        "mean service-call latency of one iteration of the pre-fill loop (cell 22); "
        "scenario steps_per_iteration via latency_histogram",
    ),
    Unknown(
        "latency_cv", 0.05, 1.5, "", Number(0.0, 10.0, lo_open=True),
        "its coefficient of variation (Gamma latency): near-constant to heavy-tailed",
    ),
    Unknown(
        "stale", 0.0, 1.0, "", Number(0.0, 1.0),
        "scenario stale_first_reading: any probability",
    ),
    Unknown(
        "tilt", 0.0, 3.0, "deg", Number(0.0, 45.0),
        "scenario init_tilt: from the URDF's upright spawn pose to 3 degrees",
    ),
)  # fmt: skip
PARAMETERS: tuple[str, ...] = tuple(u.name for u in UNKNOWNS)
#: The ROS 1 diff-drive plugin's ``wheelTorque`` default, from its source
#: (:data:`replication.world.scenarios.PLUGIN_DEFAULT_TORQUE`): the torque's posterior
#: interval is checked against it, never fitted to it.
TORQUE_CHECK = scenarios.PLUGIN_DEFAULT_TORQUE

#: Fitted statistics: the ones the registered ``gazebo`` was calibrated on, or that
#: identify one parameter (which one is noted). The tilt's is the pre-fill's first
#: reading: the one record of a start state in the authors' output, and it depends on the
#: tilt alone (the 1 s wait's physics from it; torque, hold, latency and the stale chance
#: play no part). The log's short episodes also shorten with the tilt, but with the
#: training loop's timing too, which the held-out early lengths test.
IN_SAMPLE: dict[str, str] = {
    "quantum": "torque: the per-step change of quaternion y (linear in the torque)",
    "reversal_spacing": "hold: physics steps between reversals of direction, median",
    "mean_steps": "latency: physics steps per iteration, mean",
    "steps_1": "latency: share of 1-step iterations",
    "steps_2": "latency: share of 2-step iterations",
    "stale_share": "stale: share of failed episodes followed by a zero-reward one",
    "start_pitch_deg": "tilt: true pitch of the pre-fill's first reading (after the 1 s wait)",
}
#: Predicted, never fitted.
HELD_OUT: dict[str, str] = {
    "quantised": "share of pre-fill transitions that are whole numbers of steps",
    "reversals_per_1000": "reversals of direction per 1000 pre-fill iterations",
    "pitch_range_deg": "true pitch range of the pre-fill walk, degrees",
    "early_median_length": "median length of the log's first 12 non-zero episodes",
    "short_length": "the shortest of the log's first 12 non-zero episodes",
}
STATISTICS: tuple[str, ...] = (*IN_SAMPLE, *HELD_OUT)
#: Statistics rescaled for pyabc (its adaptive distance drops a statistic whose spread
#: is within 1e-8 of 0): the quantum in units of 1e-4 per step.
ABC_UNITS: dict[str, float] = {"quantum": 1e4}

#: Failed episodes (each followed by another episode) in the simulated log: as many as
#: the early median's non-zero episodes, so one log gives both (the authors' whole log has
#: 31, :data:`~replication.world.scenarios.GAZEBO_STALE_AFTER_FAILURE`: a simulated share
#: of 12 is less precise than theirs, and the stale posterior wider than theirs would give).
LOG_FAILURES = evidence.EARLY_EPISODES
#: A log stops after this many iterations even if it has fewer failures (a world in which
#: random episodes reach the 2000-iteration cap).
MAX_LOG_ITERATIONS = 8_000
#: The stale share of a log without a failed episode (none to follow): mid-prior.
NO_FAILURE_SHARE = 0.5
#: The smallest population accepted: an interval needs particles.
MIN_POPULATION = 20
#: The posterior credible level.
CREDIBLE = 0.95


# --- the simulator --------------------------------------------------------------------
def scenario(params: Mapping[str, float], base: str = "gazebo") -> scenarios.Scenario:
    """The registered ``base`` with the unknowns set (the hold rounded to whole steps)."""
    dt = scenarios.get(base).physics_dt
    return scenarios.get(
        base,
        torque_limit=float(params["torque"]),
        command_hold=round(float(params["hold"]) / dt) * dt,
        steps_per_iteration=latency_histogram(params["latency_mean"], params["latency_cv"]),
        stale_first_reading=float(params["stale"]),
        init_tilt=float(params["tilt"]),
    )


def particle_seed(params: Mapping[str, float]) -> int:
    """A simulation's seed, from its parameters' values (one particle, one seed)."""
    values = np.array([float(params[p]) for p in PARAMETERS], dtype=np.float64)
    return int.from_bytes(hashlib.blake2b(values.tobytes(), digest_size=4).digest(), "little")


def _prefill(e, rng: np.random.Generator) -> np.ndarray:
    """The notebook's pre-fill (cell 22): from the session's first, running reset,
    :data:`~replication.evidence.PREFILL_ITERATIONS` random actions, never reset; the
    quaternion y before the first and after each."""
    e.reset_reading()
    n = evidence.PREFILL_ITERATIONS
    qy = np.empty(n + 1)
    qy[0] = e.physics.orientation()[2]
    for i, a in enumerate(rng.integers(0, len(env.PAPER_ACTIONS), n), 1):
        e.advance(env.PAPER_ACTIONS[a])
        qy[i] = e.physics.orientation()[2]
    return qy


def _training_log(e, rng: np.random.Generator, failures: int) -> np.ndarray:
    """Random-policy episodes through the training loop (cell 28's order), each ended as
    that loop ends one (physics paused), until ``failures`` failed episodes were each
    followed by another (or :data:`MAX_LOG_ITERATIONS` ran): their lengths."""
    cap = e.scenario.max_iterations
    lengths: list[int] = []
    failed = 0  # failed episodes followed by another
    while failed < failures and sum(lengths) < MAX_LOG_ITERATIONS:
        failed += bool(lengths) and 1 < lengths[-1] < cap
        e.reset_reading()
        for a in rng.integers(0, len(env.PAPER_ACTIONS), cap):
            _, out, truncated = e.advance(env.PAPER_ACTIONS[a], training=True)
            if out or truncated:
                break
        e.state.end_episode()
        lengths.append(e.iteration)
    return np.asarray(lengths, dtype=np.int64)


def statistics(qy: np.ndarray, lengths: np.ndarray) -> dict[str, float]:
    """Every statistic of :data:`STATISTICS` from a pre-fill trace and a training log.

    A walk with fewer than two reversals has its reversal spacing censored at the walk's
    own physics steps (``mean_steps`` times its measured transitions); a log without a
    failed episode has the stale share :data:`NO_FAILURE_SHARE`."""
    fp = evidence.prefill_fingerprints(qy)
    if not math.isfinite(fp["reversal_spacing"]):
        fp["reversal_spacing"] = fp["mean_steps"] * (len(qy) - 1 - evidence.PREFILL_SKIP)
    stale, failed = evidence.stale_after_failure(lengths)
    real = lengths[lengths > 1][: evidence.EARLY_EPISODES]
    return {
        **{k: fp[k] for k in ("quantum", "reversal_spacing", "mean_steps", "steps_1")},
        "steps_2": fp["steps_2"],
        "stale_share": stale / failed if failed else NO_FAILURE_SHARE,
        "short_length": float(real.min()) if len(real) else math.nan,
        **{k: fp[k] for k in ("quantised", "reversals_per_1000", "pitch_range_deg")},
        "early_median_length": float(np.median(real)) if len(real) else math.nan,
        "start_pitch_deg": math.degrees(2.0 * math.asin(qy[0])),
    }


def simulate(
    params: Mapping[str, float],
    seed: int | None = None,
    failures: int = LOG_FAILURES,
    base: str = "gazebo",
) -> dict[str, float]:
    """Parameters -> every statistic, from one session of the Gazebo world as the
    authors' notebook ran it: the pre-fill, then a random-policy training log of
    ``failures`` failed episodes. ``seed``: default :func:`particle_seed`."""
    seed = particle_seed(params) if seed is None else seed
    e = env.load(scenario(params, base), seed=seed)
    rng = np.random.default_rng(seed)
    qy = _prefill(e, rng)
    return statistics(qy, _training_log(e, rng, failures))


def observed() -> dict[str, float]:
    """The authors' values of every statistic (:mod:`replication.authors`)."""
    lengths = authors.episode_log()["length"].to_numpy()
    # the log's stale share counts its whole log; its early episodes are its first 12
    return statistics(evidence.authors_prefill_qy(), lengths)


def registered(base: str = "gazebo") -> dict[str, float]:
    """The values the registered ``base`` uses, as these parameters: its latency as the
    mean of its steps-per-iteration histogram and the ``latency_cv`` whose histogram is
    nearest to it (total variation, at that mean); NaN where it sets none."""
    g = scenarios.get(base)
    shares = np.asarray(g.steps_per_iteration)
    mean, cv = math.nan, math.nan
    if shares.size:
        mean = float(shares @ np.arange(len(shares))) * STEP_MS

        def distance(c: float) -> float:
            h = np.asarray(latency_histogram(mean, c))
            return float(np.abs(h[: len(shares)] - shares).sum() + h[len(shares) :].sum())

        cv = float(min(np.linspace(0.05, 1.5, 146), key=distance))
    stale = math.nan if g.stale_first_reading is None else float(g.stale_first_reading)
    return {
        "torque": g.torque_limit,
        "hold": g.command_hold,
        "latency_mean": mean,
        "latency_cv": cv,
        "stale": stale,
        "tilt": g.init_tilt,
    }


# --- the inference --------------------------------------------------------------------
@dataclass(frozen=True)
class Budget:
    """How much the inference simulates."""

    population: int
    """Particles per generation of ABC-SMC."""
    generations: int
    """Generations of ABC-SMC (each with a tolerance below the last's)."""
    draws: int
    """Posterior draws simulated for the posterior predictive."""
    failures: int = LOG_FAILURES
    """Failed episodes per simulated log (fewer: cheaper simulations, noisier statistics)."""


#: ``make replicate``: notebook 08 within 6 minutes on this 2-core machine (measured).
PIPELINE = Budget(population=50, generations=4, draws=100)
#: ``make replicate QUICK=1``: notebook 08 in about a minute (a smoke test: one
#: generation of the smallest population on short logs, a few predictive draws).
QUICK = Budget(population=MIN_POPULATION, generations=1, draws=10, failures=3)


def budget(episodes: int, population: int = 0, generations: int = 0, draws: int = 0) -> Budget:
    """The pipeline's budget for its ``episodes`` (:data:`PIPELINE` at the paper's 1500,
    :data:`QUICK` below), each of ``population``, ``generations``, ``draws`` that is not 0
    replacing the budget's.

    Raises:
        InferenceError: a field that is not 0 or a count the inference accepts.
    """
    given = {"population": population, "generations": generations, "draws": draws}
    lowest = {"population": MIN_POPULATION, "generations": 1, "draws": 1}
    for k, v in given.items():
        if not (isinstance(v, int) and not isinstance(v, bool) and (v == 0 or v >= lowest[k])):
            fail(InferenceError, k, v, f"0 (the budget's) or an integer >= {lowest[k]}")
    base = PIPELINE if episodes >= settings.EPISODES else QUICK
    return dataclasses.replace(base, **{k: v for k, v in given.items() if v})


@dataclass
class Posterior:
    """An ABC-SMC result: the last generation's particles and what produced them."""

    particles: pd.DataFrame
    """One row per particle: :data:`PARAMETERS` and ``weight`` (summing to 1)."""
    generations: pd.DataFrame
    """Per generation ``t``: ``epsilon`` (its tolerance) and ``evaluations`` (simulations
    run); ``t = -1`` is pyabc's calibration sample from the priors (the distance's first
    scales and the first tolerance)."""
    observed: dict[str, float]
    """The statistics fitted, and their values."""
    priors: dict[str, tuple[float, float]]
    """Each parameter's uniform prior."""
    base: str
    seed: int


def priors(overrides: Mapping[str, Sequence[float]] | None = None) -> dict[str, tuple]:
    """Each parameter's prior ``(lo, hi)``: :data:`UNKNOWNS`', any of them overridden.

    Raises:
        InferenceError: an unknown parameter, or a bound that is not a finite pair
            ``lo < hi`` inside the parameter's domain.
    """
    out = {u.name: (u.lo, u.hi) for u in UNKNOWNS}
    overrides = dict(overrides or {})
    bad = sorted(set(overrides) - set(out))
    if bad:
        unknown(InferenceError, "parameter(s) in priors", bad, PARAMETERS)
    for u in UNKNOWNS:
        if u.name not in overrides:
            continue
        pair = overrides[u.name]
        ok = (
            isinstance(pair, (tuple, list))
            and len(pair) == 2
            and all(is_number(v) and u.domain.accepts(v) for v in pair)
            and pair[0] < pair[1]
        )
        if not ok:
            allowed = f"a pair (lo, hi), lo < hi, each {u.domain.allowed()}"
            fail(InferenceError, f"priors.{u.name}", pair, allowed)
        out[u.name] = (float(pair[0]), float(pair[1]))
    return out


def check(
    population: int,
    generations: int,
    seed: int,
    statistics: Sequence[str],
    observed: Mapping[str, float],
    failures: int = LOG_FAILURES,
) -> None:
    """Refuses a bad budget, seed, statistic name or observation, before any compute.

    Raises:
        InferenceError: naming the field and what is allowed.
    """
    Integer(lo=MIN_POPULATION).check("population", population, InferenceError)
    Integer(lo=1).check("generations", generations, InferenceError)
    Integer(lo=1).check("failures", failures, InferenceError)
    SEED.check("seed", seed, InferenceError)
    if not isinstance(statistics, (list, tuple)) or not statistics:
        fail(InferenceError, "statistics", statistics, "a non-empty list of statistic names")
    bad = sorted(set(statistics) - set(STATISTICS))
    if bad:
        unknown(InferenceError, "statistic(s)", bad, STATISTICS)
    for s in statistics:
        if not is_number(observed.get(s)):
            fail(InferenceError, f"observed.{s}", observed.get(s), "a finite number")


@dataclass(frozen=True)
class _Model:
    """pyabc's model: a particle -> its fitted statistics (in :data:`ABC_UNITS`)."""

    statistics: tuple[str, ...]
    base: str
    failures: int

    def __call__(self, params) -> dict[str, float]:
        return scaled(simulate(params, failures=self.failures, base=self.base), self.statistics)


def scaled(values: Mapping[str, float], statistics: Sequence[str]) -> dict[str, float]:
    """The ``statistics`` of ``values`` in :data:`ABC_UNITS`, as pyabc sees them."""
    return {s: float(values[s]) * ABC_UNITS.get(s, 1.0) for s in statistics}


def distance() -> pyabc.AdaptivePNormDistance:
    """:func:`run`'s distance (its docstring): 0 at the observed statistics themselves."""
    return pyabc.AdaptivePNormDistance(p=2, scale_function=pyabc.distance.mad)


def run(
    population: int = PIPELINE.population,
    generations: int = PIPELINE.generations,
    seed: int = 0,
    observed_values: Mapping[str, float] | None = None,
    statistics: Sequence[str] = tuple(IN_SAMPLE),
    prior_bounds: Mapping[str, Sequence[float]] | None = None,
    base: str = "gazebo",
    failures: int = LOG_FAILURES,
    workers: int | None = None,
) -> Posterior:
    """ABC-SMC of :data:`UNKNOWNS` on the fitted ``statistics`` (default :data:`IN_SAMPLE`).

    The distance is pyabc's adaptive 2-norm: each statistic scaled by its median absolute
    deviation among the generation's simulations (rejected ones included), refitted every
    generation; the tolerance of each generation is the median distance of the last
    (the first's: of a calibration sample from the priors, :func:`priors`). The sampler is
    :mod:`replication.paper.abc_sampling`'s, so one ``seed`` gives one posterior.

    Args:
        observed_values: the values to fit (default: the authors', :func:`observed`).
        base: the scenario whose other fields are kept.
        failures: failed episodes per simulated log.
        workers: local processes (at most 2; default ``REPLICATION_WORKERS``, else one
            per core); with ``DASK_SCHEDULER`` set, the Dask cluster's workers.

    Raises:
        InferenceError, ScenarioError, SettingError: before any simulation.
    """
    obs = observed() if observed_values is None else dict(observed_values)
    check(population, generations, seed, statistics, obs, failures)
    bounds = priors(prior_bounds)
    scenarios.get(base)  # an unknown name fails here
    fitted = {s: float(obs[s]) for s in statistics}
    prior = pyabc.Distribution(
        **{p: pyabc.RV("uniform", lo, hi - lo) for p, (lo, hi) in bounds.items()}
    )
    np.random.seed(seed)  # pyabc draws from numpy's global generator
    log, level = logging.getLogger("ABC"), logging.getLogger("ABC").level
    log.setLevel(logging.WARNING)  # pyabc's per-generation lines: the table says it all
    model = _Model(tuple(statistics), base, failures)
    with tempfile.TemporaryDirectory(prefix="replication-abc-") as tmp:
        with abc_sampling.executor(workers) as (pool, n):
            sampler = abc_sampling.SeededSampler(pool, n, seed)
            abc = pyabc.ABCSMC(
                model, prior, distance(), population_size=population, sampler=sampler
            )
            abc.new(f"sqlite:///{Path(tmp) / 'abc.db'}", scaled(fitted, statistics))
            history = abc.run(max_nr_populations=generations)
        particles, weights = history.get_distribution(m=0, t=history.max_t)
        pops = history.get_all_populations()
    log.setLevel(level)
    particles = particles.reset_index(drop=True)[list(PARAMETERS)].astype(float)
    particles["weight"] = np.asarray(weights, dtype=float) / float(np.sum(weights))
    gens = pops[["t", "epsilon", "samples"]].rename(columns={"samples": "evaluations"})
    return Posterior(particles, gens.reset_index(drop=True), fitted, bounds, base, seed)
