"""The inference of the world's unknowns: the latency model by hand, the simulator's
statistics, a reproducible sampler, parameter recovery on synthetic data, bad input
refused before any compute, and the posterior's summaries and figures."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pyabc
import pytest

from replication import evidence
from replication.outputs.figures import inference as inference_figures
from replication.paper import abc_sampling, inference, latency, posterior
from replication.paper.inference import InferenceError, Posterior
from replication.world import scenarios

#: Synthetic truth for the recovery test (inside every prior).
TRUTH = {
    "torque": 7.0,
    "hold": 0.1,
    "latency_mean": 1.7,
    "latency_cv": 0.3,
    "stale": 0.6,
    "tilt": 1.5,
}
#: A short log keeps the tests' simulations cheap.
FAILURES = 3


# --- the latency model ----------------------------------------------------------------
def test_latency_histogram_of_a_constant_latency():
    """L = 1.7 ms always: n = floor(1.7 + U) is 1 for U < 0.3, else 2."""
    h = latency.latency_histogram(1.7, 0.0)
    assert len(h) == latency.MAX_STEPS + 1
    assert h[:3] == pytest.approx((0.0, 0.3, 0.7), abs=1e-12)
    assert sum(h[3:]) == 0.0


def test_latency_histogram_of_an_exponential_latency():
    """cv = 1 is an exponential latency (mean 1 ms): P(n >= j) = e^-(j-1) (1 - e^-1) for
    j >= 1, so p0 = e^-1, p1 = (1 - e^-1)^2, p2 = e^-1 (1 - e^-1)^2."""
    h = latency.latency_histogram(1.0, 1.0)
    e = math.exp(-1.0)
    assert h[:3] == pytest.approx((e, (1 - e) ** 2, e * (1 - e) ** 2), rel=1e-9)


@pytest.mark.parametrize("mean, cv", [(0.5, 0.05), (1.7, 0.4), (2.0, 0.6)])
def test_latency_histogram_mean_is_the_latency_mean(mean, cv):
    """E[floor(X + U)] = E[X]: the histogram's mean is the latency in steps (tails short
    enough that nothing is folded), and the scenario accepts it."""
    h = np.asarray(latency.latency_histogram(mean, cv))
    assert h.sum() == pytest.approx(1.0, abs=1e-12) and (h >= 0).all()
    assert h @ np.arange(len(h)) == pytest.approx(mean, abs=1e-6)
    scenarios.get("gazebo", steps_per_iteration=tuple(h))  # a valid histogram


def test_latency_histogram_folds_the_tail_into_the_last_entry():
    h = np.asarray(latency.latency_histogram(4.0, 1.5))
    assert h.sum() == pytest.approx(1.0, abs=1e-12)
    assert h[-1] > h[-2]  # the folded tail
    assert h @ np.arange(len(h)) < 4.0


# --- the simulator ----------------------------------------------------------------------
def test_scenario_sets_the_unknowns_and_rounds_the_hold():
    sc = inference.scenario({**TRUTH, "hold": 0.1234})
    assert sc.command_hold == pytest.approx(0.123)
    assert sc.torque_limit == 7.0 and sc.stale_first_reading == 0.6 and sc.init_tilt == 1.5
    assert sc.steps_per_iteration == latency.latency_histogram(1.7, 0.3)
    assert sc.velocity_reset and sc.publish_after_steps  # the rest is gazebo's


def test_registered_values_are_the_gazebo_scenarios():
    reg = inference.registered()
    counts = np.asarray(scenarios.GAZEBO_STEP_COUNTS)
    assert reg["torque"] == inference.TORQUE_CHECK == 5.0
    assert reg["hold"] == 0.1 and reg["tilt"] == 0.0
    assert reg["stale"] == 26 / 31
    assert reg["latency_mean"] == pytest.approx(counts @ np.arange(len(counts)) / counts.sum())
    assert inference.UNKNOWNS[3].lo <= reg["latency_cv"] <= inference.UNKNOWNS[3].hi


def test_observed_are_the_authors_values():
    obs = inference.observed()
    fp = evidence.authors_fingerprints()
    for s in ("quantum", "reversal_spacing", "mean_steps", "steps_1", "steps_2", "quantised"):
        assert obs[s] == fp[s]
    assert obs["stale_share"] == 26 / 31
    assert obs["early_median_length"] == fp["early_median_length"] == 122.0
    assert obs["short_length"] == 28.0  # the shortest of 28, 63, 66, 139, ...
    qy0 = evidence.authors_prefill_qy()[0]
    assert obs["start_pitch_deg"] == pytest.approx(math.degrees(2 * math.asin(qy0)))
    assert set(obs) == set(inference.STATISTICS)


def test_statistics_censor_a_walk_without_reversals_and_a_log_without_failures():
    qy = np.r_[0.0, np.cumsum(np.full(1000, 4e-4))]  # one step of 4e-4 per iteration
    values = inference.statistics(qy, np.array([2000, 2000, 1]))
    assert values["mean_steps"] == pytest.approx(1.0)
    assert values["reversal_spacing"] == pytest.approx(900.0)  # the walk's own steps
    assert values["stale_share"] == inference.NO_FAILURE_SHARE
    assert values["early_median_length"] == 2000.0 and values["short_length"] == 2000.0


def test_simulate_is_a_function_of_the_parameters():
    a = inference.simulate(TRUTH, failures=FAILURES)
    assert a == inference.simulate(TRUTH, failures=FAILURES)
    assert a != inference.simulate(
        TRUTH, seed=inference.particle_seed(TRUTH) + 1, failures=FAILURES
    )
    assert set(a) == set(inference.STATISTICS)
    assert all(math.isfinite(v) for v in a.values())
    # the torque sets the quantum, linearly
    b = inference.simulate({**TRUTH, "torque": 3.5}, failures=FAILURES)
    assert b["quantum"] / a["quantum"] == pytest.approx(0.5, rel=0.02)


def test_the_log_counts_its_failures():
    import replication.env as env

    e = env.load(inference.scenario(TRUTH), seed=0)
    rng = np.random.default_rng(0)
    lengths = inference._training_log(e, rng, FAILURES)
    assert evidence.stale_after_failure(lengths)[1] == FAILURES
    assert 1 < lengths[-2] < 2000  # the last episode follows the last failure


# --- bad input --------------------------------------------------------------------------
@pytest.fixture
def no_simulation(monkeypatch):
    """Any simulation fails the test: a refusal must come first."""

    def boom(*args, **kwargs):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr(inference, "simulate", boom)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"prior_bounds": {"torque": (12.0, 2.0)}}, "'priors.torque' is (12.0, 2.0)"),
        ({"prior_bounds": {"hold": (0.0, math.inf)}}, "'priors.hold' is (0.0, inf)"),
        ({"prior_bounds": {"tilt": (1.0,)}}, "'priors.tilt' is (1.0,)"),
        (
            {"prior_bounds": {"stale": (0.5, 1.5)}},
            "allowed: a pair (lo, hi), lo < hi, each a number in [0, 1]",
        ),
        ({"prior_bounds": {"torq": (2.0, 3.0)}}, "unknown parameter(s) in priors 'torq'"),
        ({"population": 5}, "'population' is 5; allowed: an integer >= 20"),
        ({"generations": 0}, "'generations' is 0"),
        ({"seed": -1}, "'seed' is -1"),
        ({"statistics": ["quantum", "quantums"]}, "unknown statistic(s) 'quantums'"),
        ({"statistics": []}, "'statistics' is []"),
        ({"observed_values": {"quantum": 4e-4}}, "'observed.reversal_spacing' is None"),
        ({"base": "gazebos"}, "unknown scenario 'gazebos'"),
    ],
)
def test_bad_input_is_refused_before_any_simulation(kwargs, needle, no_simulation):
    with pytest.raises(scenarios.ScenarioError if "base" in kwargs else InferenceError) as err:
        inference.run(**{"population": 20, "generations": 1, **kwargs})
    assert needle in str(err.value)


def test_bad_predictive_draws_are_refused(no_simulation):
    with pytest.raises(InferenceError, match="'draws' is 0"):
        posterior.predictive(_hand_posterior(), draws=0)


# --- the sampler ------------------------------------------------------------------------
def _toy_model(p) -> dict:
    """y = mu + noise (numpy's global generator: seeded per evaluation by the sampler)."""
    return {"y": p["mu"] + 0.1 * np.random.normal()}


def _toy_run(executor, workers: int) -> pd.DataFrame:
    prior = pyabc.Distribution(mu=pyabc.RV("uniform", -1.0, 2.0))
    sampler = abc_sampling.SeededSampler(executor, workers, seed=7)
    abc = pyabc.ABCSMC(
        _toy_model, prior, pyabc.PNormDistance(p=2), population_size=30, sampler=sampler
    )
    abc.new("sqlite://", {"y": 0.3})  # in memory
    history = abc.run(max_nr_populations=3)
    df, w = history.get_distribution(t=history.max_t)
    return df.assign(weight=w).reset_index(drop=True)


def test_seeded_sampler_gives_one_posterior_whatever_the_workers():
    """Evaluation i of generation t is seeded from (seed, t, i), and a generation is the
    evaluations up to its n-th acceptance: in this process or on 2 processes, the same."""
    one = _toy_run(abc_sampling.InProcess(), 1)
    with abc_sampling.executor(2) as (pool, n):
        two = _toy_run(pool, n)
    pd.testing.assert_frame_equal(one, two)
    assert abs(posterior.weighted_quantile(one["mu"], one["weight"], 0.5) - 0.3) < 0.2


def test_evaluation_seeds_differ_by_generation_and_number():
    s = {abc_sampling.evaluation_seed(0, t, i) for t in (-1, 0, 1) for i in range(50)}
    assert len(s) == 150


# --- the inference ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def synthetic():
    """The statistics of the synthetic truth (its own seed), fitted by a small ABC-SMC."""
    obs = inference.simulate(TRUTH, seed=123, failures=FAILURES)
    post = inference.run(20, 4, seed=1, observed_values=obs, failures=FAILURES, workers=2)
    return obs, post


#: The parameters a small population recovers: each has a statistic of its own with little
#: noise (the quantum, the reversal spacing, the mean steps). The latency's spread, the
#: stale chance and the tilt rest on noisy ones; a population of 20 weighted particles
#: gives their 95 % intervals too narrow to promise coverage (the slow test checks all).
RECOVERED = ("torque", "hold", "latency_mean")


def test_parameter_recovery_on_synthetic_data(synthetic):
    _, post = synthetic
    table = posterior.summary(post).set_index("parameter")
    for p in RECOVERED:
        assert table.loc[p, "ci_lo"] <= TRUTH[p] <= table.loc[p, "ci_hi"], p
    # and a wrong torque (the truth 7 N m; 3 and 11 lie inside the prior) is excluded
    assert not table.loc["torque", "ci_lo"] <= 3.0 <= table.loc["torque", "ci_hi"]
    assert not table.loc["torque", "ci_lo"] <= 11.0 <= table.loc["torque", "ci_hi"]
    # narrower than the prior: a small budget concentrates little (the slow test: more)
    assert table.loc["torque", "ci_share_of_prior"] < 1.0
    assert table.loc["hold", "ci_share_of_prior"] < 1.0
    assert post.particles["weight"].sum() == pytest.approx(1.0)
    assert len(post.particles) == 20
    assert list(post.generations["t"]) == [-1, 0, 1, 2, 3]


def _cheap(params, seed=None, failures=inference.LOG_FAILURES, base="gazebo"):
    """A stand-in simulator: seeded noise around a function of the parameters."""
    rng = np.random.default_rng(inference.particle_seed(params) if seed is None else seed)
    return {s: float(params["torque"]) * 1e-4 + rng.normal(0, 1e-5) for s in inference.STATISTICS}


def test_same_seed_same_posterior(monkeypatch):
    """One seed, one posterior, in this process or on 2 (forked: they see the stand-in);
    another seed, another posterior."""
    monkeypatch.setattr(inference, "simulate", _cheap)
    obs = _cheap(TRUTH, seed=0)
    runs = [
        inference.run(20, 2, seed=s, observed_values=obs, workers=w)
        for s, w in ((5, 1), (5, 2), (6, 1))
    ]
    pd.testing.assert_frame_equal(runs[0].particles, runs[1].particles)
    pd.testing.assert_frame_equal(runs[0].generations, runs[1].generations)
    assert not runs[0].particles.equals(runs[2].particles)


def test_distance_is_zero_at_the_authors_statistics():
    """The adaptive distance, its scales from a calibration sample: each statistic at the
    authors' value + k * u, k = -2 ... 2, so its median absolute deviation is u."""
    from pyabc.population import Particle, Sample

    fitted = tuple(inference.IN_SAMPLE)
    authors = inference.scaled(inference.observed(), fitted)
    unit = {s: 0.1 * (abs(v) or 1.0) for s, v in authors.items()}
    sample = Sample(record_rejected=True)
    for k in (-2, -1, 0, 1, 2):
        stats = {s: v + k * unit[s] for s, v in authors.items()}
        par = pyabc.Parameter({"torque": 5.0})
        sample.append(Particle(0, par, 1.0, stats, np.inf, True))
    d = inference.distance()
    d.initialize(t=0, get_sample=lambda: sample, x_0=authors, total_sims=5)
    assert d(authors, authors, t=0) == 0.0
    one = {**authors, "quantum": authors["quantum"] + unit["quantum"]}
    assert d(one, authors, t=0) == pytest.approx(1.0)  # one MAD on one statistic
    both = {**one, "mean_steps": authors["mean_steps"] - 2 * unit["mean_steps"]}
    assert d(both, authors, t=0) == pytest.approx(math.sqrt(1.0 + 4.0))  # the 2-norm


@pytest.mark.parametrize(
    "field, value, allowed",
    [
        ("population", 5, "0 (the budget's) or an integer >= 20"),
        ("generations", -1, "0 (the budget's) or an integer >= 1"),
        ("draws", 2.5, "0 (the budget's) or an integer >= 1"),
    ],
)
def test_a_bad_budget_names_the_field(field, value, allowed):
    with pytest.raises(InferenceError) as err:
        inference.budget(1500, **{field: value})
    assert f"'{field}' is {value}" in str(err.value) and allowed in str(err.value)


def test_budget_quick_below_the_papers_episodes_and_overrides():
    assert inference.budget(1500) == inference.PIPELINE
    assert inference.budget(100) == inference.QUICK
    assert inference.budget(100, draws=7).draws == 7
    assert inference.budget(100, draws=7).population == inference.QUICK.population


@pytest.mark.slow
def test_parameter_recovery_with_a_larger_population():
    obs = inference.simulate(TRUTH, seed=321)
    post = inference.run(100, 4, seed=2, observed_values=obs)
    table = posterior.summary(post).set_index("parameter")
    for p, value in TRUTH.items():
        assert table.loc[p, "ci_lo"] <= value <= table.loc[p, "ci_hi"], p
    assert table.loc["torque", "ci_share_of_prior"] < 0.1
    assert table.loc["hold", "ci_share_of_prior"] < 0.6


# --- the posterior's summaries ----------------------------------------------------------
def _hand_posterior() -> Posterior:
    particles = pd.DataFrame(
        {p: [TRUTH[p]] * 4 for p in inference.PARAMETERS}
        | {"torque": [4.0, 5.0, 6.0, 7.0], "weight": [0.25] * 4}
    )
    return Posterior(
        particles=particles,
        generations=pd.DataFrame({"t": [0], "epsilon": [1.0], "evaluations": [4]}),
        observed={},
        priors=inference.priors(),
        base="gazebo",
        seed=0,
    )


def test_weighted_quantile_by_hand():
    assert posterior.weighted_quantile([1, 2, 3, 4], [1, 1, 1, 1], 0.5) == 2.5
    # weights 1, 3: the first value's mass is centred at 1/8, the second's at 5/8, and
    # between them the quantile runs linearly: the median is 10 + 10 (0.5 - 1/8) / (1/2)
    assert posterior.weighted_quantile([10, 20], [1, 3], 0.5) == pytest.approx(17.5)
    assert posterior.weighted_quantile([10, 20], [1, 3], [0.0, 1.0]).tolist() == [10, 20]


def test_percentile_is_mid_rank():
    assert posterior.percentile(2.0, [1, 2, 2, 3]) == 50.0
    assert posterior.percentile(0.0, [1, 2, 3]) == 0.0
    assert posterior.percentile(9.0, [1, 2, np.nan]) == 100.0
    assert math.isnan(posterior.percentile(1.0, []))


def test_summary_and_the_torque_check():
    table = posterior.summary(_hand_posterior()).set_index("parameter")
    t = table.loc["torque"]
    assert t["median"] == 5.5
    assert t["ci_lo"] == 4.0 and t["ci_hi"] == 7.0  # beyond the outer midpoints: the ends
    assert t["check_value"] == 5.0 and t["check_inside"]
    assert t["prior_lo"] == 2.0 and t["prior_hi"] == 12.0 and t["ci_share_of_prior"] == 0.3
    assert t["registered"] == 5.0
    assert table.loc["hold", "median"] == 0.1 and pd.isna(table.loc["hold", "check_inside"])


def test_predictive_gives_the_authors_percentile(monkeypatch):
    post = _hand_posterior()
    calls = []

    def fake(params, seed, failures, base):
        calls.append(seed)
        return {s: float(params["torque"]) for s in inference.STATISTICS}

    monkeypatch.setattr(inference, "simulate", fake)
    obs = {s: 5.0 for s in inference.STATISTICS}
    table, values = posterior.predictive(post, draws=40, seed=3, observed=obs, workers=1)
    assert len(values) == 40 and len(set(calls)) == 40  # each draw its own seed
    assert set(values["torque"]) <= {4.0, 5.0, 6.0, 7.0}
    share_below = (values["quantum"] < 5).mean()
    share_at = (values["quantum"] == 5).mean()
    row = table.set_index("statistic").loc["quantum"]
    assert row["percentile"] == pytest.approx(100 * (share_below + share_at / 2))
    assert set(table["kind"]) == {"in-sample", "held-out"}
    assert list(table["statistic"]) == [*inference.IN_SAMPLE, *inference.HELD_OUT]


# --- the figures ------------------------------------------------------------------------
def test_posterior_pairs_span_the_priors_and_mark_the_values():
    post = _hand_posterior()
    units = {u.name: u.unit for u in inference.UNKNOWNS}
    reg = inference.registered()
    fig, data = inference_figures.posterior_pairs(
        post.particles, post.priors, units, reg, posterior.CHECKS
    )
    axes = np.asarray(fig.axes[: len(post.priors) ** 2]).reshape(6, 6)
    assert axes[5, 0].get_xlim() == post.priors["torque"]
    assert axes[5, 0].get_ylim() == post.priors["tilt"]
    lines = {round(line.get_xdata()[0], 6) for line in axes[0, 0].get_lines()}
    assert lines == {5.0}  # registered 5 and the check 5 coincide
    hold_lines = {round(line.get_xdata()[0], 6) for line in axes[1, 1].get_lines()}
    assert hold_lines == {0.1}
    pd.testing.assert_frame_equal(data.drop(columns="scenario"), post.particles)
    assert set(data["scenario"]) == {"gazebo"} and "gazebo" in fig._suptitle.get_text()
    inference_figures.plt.close(fig)


def test_predictive_panels_show_the_authors_value():
    values = pd.DataFrame({"quantum": [1.0, 2.0, 3.0], "quantised": [0.5, 0.6, 0.7]})
    table = pd.DataFrame(
        {
            "statistic": ["quantum", "quantised"],
            "kind": ["in-sample", "held-out"],
            "authors": [2.0, 0.9],
            "percentile": [50.0, 100.0],
        }
    )
    fig, data = inference_figures.predictive_panels(values, table)
    assert list(data["statistic"]) == ["quantised", "quantum"]  # held-out first
    first = fig.axes[0]
    assert "percentile 100" in first.get_title()
    assert [line.get_xdata()[0] for line in first.get_lines()] == [0.9]
    assert set(data["scenario"]) == {"gazebo"}
    inference_figures.plt.close(fig)


# --- the report's section ---------------------------------------------------------------
def _report_data(posterior_table=None, predictive_table=None):
    from replication.outputs import report

    return report.ReportData(
        claims=pd.DataFrame(), settings={}, posterior=posterior_table, predictive=predictive_table
    )


def _predictive_table() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "statistic": ["quantum", "quantised", "short_length"],
            "kind": ["in-sample", "held-out", "held-out"],
            "what": ["q", "share quantised", "shortest"],
            "authors": [4.3e-4, 0.974, 28.0],
            "median": [4.3e-4, 0.95, 60.0],
            "lo": [4.0e-4, 0.90, 40.0],
            "hi": [4.6e-4, 0.99, 90.0],
            "percentile": [50.0, 80.0, 0.0],
            "draws": [100, 100, 100],
        }
    )


def test_the_report_states_the_torque_check_and_each_held_out_verdict():
    from replication.outputs.report import evidence as report_evidence

    table = posterior.summary(_hand_posterior())  # torque's interval [4, 7]
    text = "\n".join(report_evidence.inference_section(_report_data(table, _predictive_table())))
    flat = " ".join(text.split())
    assert "The torque's 95 % interval, [4, 7] N·m, contains 5 N·m" in flat
    assert "1/2 of the authors' held-out statistics" in flat
    assert "`quantised` (share quantised): the authors' 0.974 lies at percentile 80" in flat
    assert "**reproduced**" in flat and "**not reproduced**" in flat
    assert "`quantum`" not in flat  # fitted: not a held-out verdict
    moved = table.assign(ci_lo=table["ci_lo"] + 2.0)  # torque's interval [6, 7]
    flat = " ".join("\n".join(report_evidence.inference_section(_report_data(moved))).split())
    assert "[6, 7] N·m, does not contain 5 N·m" in flat
    assert "wrote no posterior predictive" in flat


def test_the_report_says_so_without_the_inferences_outputs(tmp_path, monkeypatch):
    from replication.outputs import report
    from replication.outputs.report import evidence as report_evidence

    monkeypatch.setenv("REPLICATION_RESULTS", str(tmp_path))
    tables = report.evidence_tables()
    assert tables["posterior"] is None and tables["predictive"] is None
    text = " ".join(report_evidence.inference_section(_report_data()))
    assert "Notebook 08 (the inference) wrote no posterior" in " ".join(text.split())
    # once notebook 08's tables are there, the report reads them
    posterior.summary(_hand_posterior()).to_csv(
        tmp_path / "data/08_posterior_summary.csv", index=False
    )
    _predictive_table().to_csv(tmp_path / "data/08_predictive.csv", index=False)
    tables = report.evidence_tables()
    assert list(tables["predictive"]["statistic"]) == ["quantum", "quantised", "short_length"]
    assert tables["posterior"]["parameter"].iloc[0] == "torque"
