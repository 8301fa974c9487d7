"""The report: the verdict rule on constructed cases, the claims on fixture data, the Markdown."""

from __future__ import annotations

import hashlib
import json
import math
import re
import subprocess

import numpy as np
import pandas as pd
import pytest

from replication import paths
from replication.analysis import measures, stats
from replication.analysis.stats import Interval, verdict
from replication.outputs import provenance, report
from replication.paper import claims as paper_claims
from replication.paper import discrepancies, experiments, verdicts
from replication.runs import store
from replication.runs.code_version import CODE_VERSION
from replication.world import scenarios

CAP = 100  # fixture runs use a 100-iteration cap: the paper's rewards scale by 100/2000
EPISODES = 1500


# --- the rule -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "lo, hi, target, n, expected",
    [
        (100.0, 300.0, stats.at_most(400), 5, "reproduced"),  # inside
        (500.0, math.inf, stats.at_most(400), 5, "not reproduced"),  # wholly outside
        (300.0, 500.0, stats.at_most(400), 5, "inconclusive"),  # straddles
        (400.0, 400.0, stats.at_most(400), 5, "reproduced"),  # closed end included
        (0.0, 0.0, stats.greater_than(0.0), 5, "not reproduced"),  # open end excluded
        (0.0, 5.0, stats.greater_than(0.0), 5, "inconclusive"),
        (0.0, 0.0, stats.equal_to(0.0), 3, "reproduced"),
        (0.0, 0.4, stats.equal_to(0.0), 3, "inconclusive"),
        (100.0, 300.0, stats.at_most(400), 2, "inconclusive"),  # too few seeds
        (math.nan, math.nan, stats.at_most(400), 5, "inconclusive"),  # no data
        (math.inf, math.inf, stats.at_most(400), 5, "not reproduced"),  # never, in every seed
        (80.0, 95.0, stats.near(87.5), 3, "reproduced"),
        (70.0, 95.0, stats.near(87.5), 3, "inconclusive"),
    ],
)
def test_verdict_rule(lo, hi, target, n, expected):
    assert verdict(lo, hi, target, n)[0] == expected


def test_short_runs_with_censored_seeds_decide_nothing():
    # Inside the claim, but a seed has not shown the event and the runs are too short.
    v, why = verdict(10.0, 20.0, stats.at_most(400), 5, short_and_censored=True)
    assert v == "inconclusive" and "horizon" in why


def test_intervals():
    assert stats.near(1750).describe() == "in [1575, 1925]"
    assert stats.between(50, 60).scaled(CAP / 2000).describe() == "in [2.25, 3.3]"
    assert stats.at_most(400).describe() == "<= 400"
    assert stats.greater_than(0).describe() == "> 0"
    assert stats.equal_to(0).describe() == "= 0"
    assert Interval(1, 2).meets(2, 3) and not Interval(1, 2, hi_closed=False).meets(2, 3)


def test_bootstrap_ci():
    assert stats.bootstrap([4.0, 4.0, 4.0]) == (4.0, 4.0, 4.0)
    assert stats.bootstrap([7.0]) == (7.0, 7.0, 7.0)
    assert all(math.isnan(x) for x in stats.bootstrap([]))
    mean, lo, hi = stats.bootstrap([1.0, 2.0, 3.0, 4.0, 5.0])
    assert mean == 3.0 and 1.0 <= lo < 3.0 < hi <= 5.0
    # The same seed gives the same interval; the interval ends are resampled means.
    assert stats.bootstrap([1.0, 2.0, 3.0, 4.0, 5.0]) == (mean, lo, hi)
    assert (lo * 5).is_integer() and (hi * 5).is_integer()
    # A never-seen event (inf) makes the upper end infinite, not NaN.
    m, lo, hi = stats.bootstrap([10.0, 20.0, math.inf])
    assert m == math.inf and lo >= 10.0 and hi == math.inf


# --- fixture data ---------------------------------------------------------------------------
def _run(kind, hidden, gamma, alpha, seed, full, returns=None):
    """A tidy run table: ``full`` marks full-length episodes, others return ``returns``."""
    full = np.asarray(full, dtype=bool)
    n = len(full)
    r = (
        np.full(n, 5.0)
        if returns is None
        else np.broadcast_to(np.asarray(returns, dtype=float), (n,)).copy()
    )
    ret = np.where(full, float(CAP), r)
    return pd.DataFrame(
        {
            "key": f"{kind}-{hidden}-{gamma}-{alpha}-{seed}",
            "kind": kind,
            "scenario": "learnable",
            "overrides": "",
            "max_iterations": CAP,
            "seed": seed,
            "alpha": alpha,
            "gamma": gamma,
            "hidden": hidden,
            "episode": np.arange(n),
            "return": ret,
            "length": np.where(full, CAP, ret + 1).astype(int),
            "terminated": ~full,
            "truncated": full,
            "diverged": False,
        }
    )


def _from(first: int | None, n: int = EPISODES, alternate: bool = False) -> np.ndarray:
    """Full from episode number ``first`` (from 1) on; every other one if ``alternate``."""
    full = np.zeros(n, dtype=bool)
    if first is not None:
        full[first - 1 :] = True
        if alternate:
            full[first::2] = False
    return full


@pytest.fixture(scope="module")
def training() -> pd.DataFrame:
    runs = []
    for seed, (q07, q08, d65, d2_07, d2_08) in enumerate(
        [(101, 51, 150, 31, 100), (151, 61, 160, 25, 300), (201, 71, 170, 40, None)]
    ):
        runs.append(_run("qlearning", "", 0.999, 0.7, seed, _from(q07, alternate=True)))
        runs.append(_run("qlearning", "", 0.999, 0.8, seed, _from(q08)))
        runs.append(_run("qlearning", "", 0.999, 0.65, seed, _from(None)))
        d65_returns = np.where(np.arange(EPISODES) < 100, 88.0, 50.0)  # 1750 * 100 / 2000 = 87.5
        runs.append(_run("dqn", "20x20", 0.999, 0.65, seed, _from(d65), d65_returns))
        runs.append(_run("dqn", "20x20", 0.999, 0.7, seed, _from(None), 55.0))  # "about 50-60"
        runs.append(_run("dqn", "20x20", 0.999, 0.8, seed, _from(None), 40.0))
        runs.append(_run("dqn", "40x40", 0.9, 0.7, seed, _from(d2_07)))
        runs.append(_run("dqn", "40x40", 0.9, 0.8, seed, _from(d2_08)))
    return pd.concat(runs, ignore_index=True)


def _rollout(controller, seed, held, cap=CAP, amplitude=1.0):
    n = min(held + 1, cap)
    it = np.arange(1, n + 1)
    terminated = held < cap
    return pd.DataFrame(
        {
            "controller": controller,
            "seed": seed,
            "iteration": it,
            "time_s": it * 0.001,
            "pitch_true_deg": np.linspace(0, 5.5 if terminated else amplitude, n),
            "command_m_s": 1.0,
            "reward": np.r_[np.ones(n - 1), 0.0 if terminated else 1.0],
            "terminated": np.r_[np.zeros(n - 1, bool), terminated],
            "truncated": np.r_[np.zeros(n - 1, bool), not terminated],
        }
    )


@pytest.fixture(scope="module")
def rollouts() -> pd.DataFrame:
    parts = []
    for seed, lqr in enumerate([10, 20, 30]):
        parts += [
            _rollout("PID", seed, CAP),
            _rollout("fuzzy P", seed, CAP, amplitude=2.0),  # holds as long, swings wider
            _rollout("LQR (authors)", seed, lqr),
        ]
    out = pd.concat(parts, ignore_index=True)
    out.attrs["scenario"] = "learnable"
    return out


EXPECTED = {
    "Q0": "not reproduced",  # alpha 0.7 and 0.8 do reach the cap: 2 of 3 alphas per seed
    "Q1": "reproduced",  # first full at 101, 151, 201 <= 400
    "Q2": "reproduced",
    "Q3": "reproduced",  # alpha 0.65 never reaches the cap in 1500 episodes
    "Q4": "reproduced",  # 0.7 fails every other episode after its first full one, 0.8 never
    "Q1/200": "inconclusive",  # no runs capped at 200 in the fixture
    "Q2/200": "inconclusive",
    "Q3/200": "inconclusive",
    "Q4/200": "inconclusive",
    "D0": "reproduced",  # 0.65's mean reward ~97 against 55 and 40
    "D1": "reproduced",  # 88 in [78.75, 96.25]
    "D2": "reproduced",  # 150-170 <= 200
    "D2m": "reproduced",  # the moving average reaches 95 % ten episodes earlier: 140-160
    "D3": "reproduced",  # 55 in [45, 66]: short episodes do not scale with the cap
    "D4": "not reproduced",  # 40 < 45
    "D5": "reproduced",
    "D5m": "reproduced",  # 26, 20, 35
    "D6": "inconclusive",  # 100, 300, never: the interval straddles 200
    "D6m": "inconclusive",  # 95, 295, never
    "N1": "reproduced",  # 31, 25, 40 in [15.5, 62]
    "N2": "reproduced",  # every seed is full from episode 40 at the latest, so from 45 on
    "C1": "reproduced",  # PID holds 100, LQR 10-30
    "C2": "reproduced",  # fuzzy holds as long as PID (a tie): PID's RMS pitch is smaller
    "C3": "reproduced",
}


def test_claims_on_fixture_data(training, rollouts):
    claims = verdicts.evaluate_claims(training, rollouts, n_boot=2000, iterations=CAP)
    got = dict(zip(claims["id"], claims["verdict"], strict=True))
    assert got == EXPECTED
    row = claims.set_index("id")
    assert row.loc["Q1", "mean"] == pytest.approx((101 + 151 + 201) / 3)
    assert row.loc["Q1", "per_seed"] == "0: 101, 1: 151, 2: 201"
    assert row.loc["Q4", "mean"] == pytest.approx(0.5, abs=0.01)
    assert row.loc["D1", "target"] == "in [78.75, 96.25]"  # 1750 scaled to a 100-iteration cap
    assert row.loc["D3", "target"] == "in [45, 66]"  # not scaled
    assert row.loc["D6", "ci_hi"] == math.inf
    assert row.loc["C1", "mean"] == pytest.approx(80.0)
    assert row.loc["C2", "reason"].startswith("every seed tied: judged on RMS true pitch")
    assert row.loc["C2", "mean"] < 0  # PID's RMS minus fuzzy's
    assert row.loc["Q0", "mean"] == pytest.approx(2 / 3)  # per seed, averaged over alphas
    assert row.loc["D2m", "per_seed"] == "0: 140, 1: 150, 2: 160"
    measured = [c for c in EXPECTED if not c.endswith("/200")]
    assert (row.loc[measured, "n_seeds"].drop(["Q4"]) == 3).all()
    assert set(row.loc[measured, "scenario"]) == {"learnable"}


def test_capped_claims_measure_only_the_runs_of_their_cap(training, rollouts):
    capped = training[training["kind"] == "qlearning"].copy()
    capped["max_iterations"] = 200
    capped["key"] = capped["key"] + "-200"
    both = pd.concat([training, capped], ignore_index=True)
    claims = verdicts.evaluate_claims(both, rollouts, n_boot=500, iterations=CAP)
    row = claims.set_index("id")
    assert row.loc["Q1/200", "per_seed"] == row.loc["Q1", "per_seed"] == "0: 101, 1: 151, 2: 201"
    assert row.loc["Q1/200", "cap"] == 200 and row.loc["Q1", "cap"] == CAP
    assert "capped at 200" in row.loc["Q1/200", "measure"]


def test_every_claim_of_the_reference_is_covered():
    ids = {c.id for c in paper_claims.CLAIMS}
    assert ids == set(EXPECTED)
    assert all(c.measure in measures.MEASURES for c in paper_claims.CLAIMS)


def test_short_runs_and_few_seeds_are_inconclusive(training, rollouts):
    short = training[training["episode"] < 50]  # nobody's first full Q-learning episode yet
    claims = verdicts.evaluate_claims(short, rollouts, n_boot=500, iterations=CAP).set_index("id")
    assert claims.loc["Q1", "verdict"] == "inconclusive"
    assert "horizon" in claims.loc["Q1", "reason"]
    assert claims.loc["Q3", "verdict"] == "inconclusive"  # "never" needs the full 1500
    one = verdicts.evaluate_claims(
        training[training["seed"] == 0], rollouts[rollouts["seed"] == 0], n_boot=500, iterations=CAP
    )
    assert set(one["verdict"]) == {"inconclusive"}
    assert one.set_index("id").loc["Q1", "reason"] == "1 seed < 3"


def test_measures():
    run = _run("qlearning", "", 0.999, 0.7, 0, _from(3, n=10))
    assert measures.first_full_episode(run) == (3.0, False)
    assert measures.first_full_episode(_run("qlearning", "", 0.999, 0.7, 0, _from(None, n=10))) == (
        math.inf,
        True,
    )
    assert measures.ever_full(run) == (1.0, False)
    assert measures.full_fraction_from(run, 5) == (1.0, False)
    assert measures.full_fraction_last(run, 4) == (1.0, False)
    assert measures.full_fraction_last(run, 40) == (0.8, True)
    assert measures.mean_return_first(run, 2) == (5.0, False)
    assert measures.instability(run) == (0.0, False)
    alt = _run("qlearning", "", 0.999, 0.7, 0, _from(1, n=9, alternate=True))
    assert measures.instability(alt) == (0.5, False)


def test_identical_across_finds_parameters_without_effect(training):
    # Fixture: 20x20 alphas differ (88/55/40), 40x40 alphas differ in their first full episode.
    assert measures.identical_across(training, "alpha").empty
    same = pd.concat(
        [_run("dqn", "8x8", 0.9, a, s, _from(10 + s, n=30)) for a in (0.6, 0.9) for s in (0, 1)],
        ignore_index=True,
    )
    found = measures.identical_across(same, "alpha")
    assert len(found) == 1
    assert found.iloc[0]["alpha"] == [0.6, 0.9] and found.iloc[0]["seeds"] == [0, 1]
    assert report.markdown_table(found).splitlines()[-1].endswith("| 0.6, 0.9 | 0, 1 |")
    differs = same.copy()
    differs.loc[
        (differs["alpha"] == 0.9) & (differs["seed"] == 1) & (differs["episode"] == 0), "length"
    ] = 3
    assert measures.identical_across(differs, "alpha").empty


# --- the document ---------------------------------------------------------------------------
def _data(claims, **kw) -> report.ReportData:
    settings = {
        "scenario": "learnable",
        "seeds": [0, 1, 2],
        "episodes": EPISODES,
        "iterations": CAP,
    }
    return report.ReportData(claims=claims, settings={**settings, **kw.pop("settings", {})}, **kw)


def test_report_markdown(training, rollouts, tmp_path):
    claims = verdicts.evaluate_claims(training, rollouts, n_boot=500, iterations=CAP)
    claims["scenario"] = "learnable"
    controllers = experiments.rollout_summary(rollouts).assign(scenario="learnable")
    runs = pd.DataFrame({"wall_time_s": [2.0, 3.0], "iterations": [1000, 4000], "host": ["a", "a"]})
    prov = provenance.provenance(
        [0, 1, 2], runs, {"notebooks": {"02_qlearning": 12.0}, "total_s": 30.0}
    )
    fig = paths.results() / "figures" / "fig4_qlearning.png"
    data = _data(claims, training=training, controllers=controllers, prov=prov, figures=[fig])
    path = report.write(report.build(data), tmp_path / "REPORT.md")
    body = path.read_text()
    lines = body.splitlines()
    assert lines[0].startswith("# Replication report")
    # the first screen: the headline, then one row per claim in the primary scenario
    first = "\n".join(lines[:60])
    assert "## In short" in first and "## The paper's claims in `learnable`" in first
    for cid in EXPECTED:
        assert re.search(rf"^\| {re.escape(cid)} \| ", body, re.M), cid
    q1 = next(line for line in lines if line.startswith("| Q1 | Q-learning"))
    assert "| reproduced |" in q1 and "151 [101, 201] against <= 400" in q1
    assert all(len(line) <= 200 for line in lines if not line.startswith("|"))  # prose is wrapped
    # the per-scenario table keeps a value per cell
    header = next(line for line in lines if line.startswith("| # | scenario | measure"))
    assert header.startswith(
        "| # | scenario | measure | holds if | mean | CI low | CI high | seeds | verdict |"
    )
    # The discrepancy table has one column per registered scenario, read from the registry.
    header = next(line for line in lines if line.startswith("| item |"))
    for name in scenarios.REGISTRY:
        assert f"`{name}`" in header
    row = next(line for line in lines if line.startswith("| pitch the agents read"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    cols = [c.strip() for c in header.strip("|").split("|")]
    for name, sc in scenarios.REGISTRY.items():
        assert cells[cols.index(f"`{name}`")] == sc.pitch_reading
    assert len(discrepancies.DISCREPANCIES) >= 12
    assert "shared/reference" not in body  # every source is inside the repository
    # Provenance: the lock's hash, the machine, the sweep's speed.
    lock_hash = hashlib.sha256(paths.ENVIRONMENT_LOCK.read_bytes()).hexdigest()
    assert f"environment lock sha256: `{lock_hash}`" in body
    assert re.search(r"git commit: `[0-9a-f]{40}", body)
    assert "sweep: 2 runs, 5 s of compute, 5000 iterations, 1000 iterations/s" in body
    assert "pipeline: 02_qlearning 12 s" in body
    assert "![Fig. 4: Rewards for different α](figures/fig4_qlearning.png)" in body
    assert "The paper: *Rewards for different α*" in body
    assert "| learnable | PID | 3 | 100 | 100 |" in body
    assert "Smoke test" not in body


def test_a_report_of_other_settings_opens_with_a_smoke_test_banner(training, rollouts):
    claims = verdicts.evaluate_claims(training, rollouts, n_boot=200, iterations=CAP)
    body = report.build(_data(claims, settings={"quick": True}))
    assert "> **Smoke test" in "\n".join(body.splitlines()[:4])


def test_the_deviations_of_learnable_are_stated_from_the_ablation_runs(training, rollouts):
    ablation = pd.DataFrame(
        {
            "variant": ["learnable", "learnable, command_hold as paper"],  # ABLATIONS' label
            "learner": ["Q-learning", "Q-learning"],
            "seeds": [5, 5],
            "reached_cap": [5, 0],
            "first_full_median": [99.0, math.inf],
        }
    )
    dev = discrepancies.deviation_evidence(ablation).iloc[0]
    assert dev["mechanism undone"] == "command_hold as paper" and dev["undone"] == "0.1"
    assert dev["with it: reached the cap"] == "5/5" and dev["undone: reached the cap"] == "0/5"
    timing = pd.DataFrame(
        {"scenario": ["paper"], "control_period": [1], "median": [12.0], "max": [30]}
        | {"median_in_authors_range": [False]}
    )
    claims = verdicts.evaluate_claims(training, rollouts, n_boot=200, iterations=CAP)
    body = report.build(_data(claims, ablations={"learnable": ablation}, timing=timing))
    assert (
        "| command_hold as paper | Q-learning | command_hold | 0 | 0.1 | 5/5 | 99 | 0/5 | never |"
        in body
    )
    assert "28-215" in body and "| paper | 1 | 12 | False |" in body
    # Without runs, no number is claimed.
    assert "(no ablation runs)" in report.build(_data(claims, ablations={"learnable": None}))


def test_the_physics_floor_counts_the_runs_computed_in_this_pipeline_run(tmp_path):
    root = tmp_path / "runs"
    committed = [("a" * 12, 100.0, 1_000_000), ("b" * 12, 200.0, 3_000_000), ("c" * 12, 10.0, 7)]
    for key, t, steps in committed:  # the last one was committed before the pipeline started
        d = root / key
        d.mkdir(parents=True)
        info = {"committed_unix": t, "physics_steps": steps, "workers": 2, "code": CODE_VERSION}
        data = json.dumps(info).encode()
        (d / "run.json").write_bytes(data)
        meta = {"key": key, "files": {"run.json": store._checksum(data)}}  # vouches for it
        (d / "meta.json").write_text(json.dumps({**meta, "digest": store._self_digest(meta)}))
    log = {"bare_step_us": 4.0, "started_unix": 50.0}
    fl = provenance.floor(log, wall_s=12.0, root=root)
    assert (fl["physics_steps"], fl["workers"], fl["runs"]) == (4_000_000, 2, 2)
    assert fl["floor_s"] == pytest.approx(8.0) and fl["wall_over_floor"] == pytest.approx(1.5)
    line = provenance.floor_line(fl)
    assert line == (
        "physics floor: 8 s (4,000,000 physics steps × 4.00 µs per bare step ÷ 2 workers); "
        "wall/floor: 1.50"
    )
    assert provenance.floor({"started_unix": 50.0}) is None  # no B measured: no line
    cached = provenance.floor({"bare_step_us": 4.0, "started_unix": 500.0}, wall_s=3.0, root=root)
    assert (cached["physics_steps"], cached["runs"]) == (0, 0)  # every run from the cache
    assert provenance.floor_line(cached) == (
        "physics floor: none (every run was cached: this pipeline run computed no physics; "
        "wall 3 s)"
    )
    md = tmp_path / "REPORT.md"
    md.write_text("## Provenance\n\n- physics floor: 1 s (old); wall/floor: 9.00\n- packages: x\n")
    assert report.update_floor(fl, md)
    assert md.read_text() == f"## Provenance\n\n- {line}\n- packages: x\n"


def test_provenance_calls_a_change_to_results_no_uncommitted_change(tmp_path, monkeypatch):
    # A throwaway repository: one committed file of code and one under results/.
    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "REPORT.md").write_text("old\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "init")
    monkeypatch.setattr(provenance.paths, "REPO_ROOT", tmp_path)
    (tmp_path / "results" / "REPORT.md").write_text("new\n")
    assert not provenance.provenance()["git_commit"].endswith("(uncommitted changes)")
    (tmp_path / "code.py").write_text("x = 2\n")
    assert provenance.provenance()["git_commit"].endswith("(uncommitted changes)")


def test_the_pipeline_finishes_the_reports_floor_line_when_it_ran_the_report(tmp_path, monkeypatch):
    from replication import pipeline

    assert pipeline.REPORT_NOTEBOOK == pipeline.NOTEBOOKS[-1]
    monkeypatch.setenv(paths.RESULTS_ENV, str(tmp_path))
    ran, finished = [], []
    monkeypatch.setattr(pipeline, "execute", lambda name, settings, stream=True: ran.append(name))
    monkeypatch.setattr(pipeline.speed, "bare_step_us", lambda scenario: 4.0)
    monkeypatch.setattr(pipeline.provenance, "floor", lambda log, wall_s: {"wall_s": wall_s})
    monkeypatch.setattr(pipeline.report, "update_floor", lambda fl: finished.append(fl) or True)
    pipeline.run(pipeline.PAPER_SETTINGS, only=[pipeline.REPORT_NOTEBOOK])
    assert ran == [pipeline.REPORT_NOTEBOOK] and len(finished) == 1
    pipeline.run(pipeline.PAPER_SETTINGS, only=[pipeline.NOTEBOOKS[0]])
    assert len(finished) == 1  # without the report there is no line to finish


def test_the_shares_of_seeds_read_k_over_n_with_their_interval():
    from replication.outputs.report import evidence

    base = {"variant": ["gazebo"], "seeds": [30], "rate": [0.1], "wilson_lo": [0.0346]}
    joint = pd.DataFrame({**base, "recipe": ["2x40"], "like": [3], "wilson_hi": [0.256]})
    rates = pd.DataFrame({**base, "id": ["D2"], "episodes": [200], "satisfy": [3]})
    rates["wilson_hi"] = 0.256
    data = _data(pd.DataFrame(), joint=joint, rates=rates)
    j = "\n".join(evidence.joint_section(data))
    r = "\n".join(evidence.rates_section(data))
    for text, first in ((j, "| gazebo | 2x40 | 3/30 |"), (r, "| gazebo | D2 | 200 | 3/30 |")):
        row = next(line for line in text.splitlines() if line.startswith("| gazebo"))
        assert row.startswith(first), row
        assert "0.1" in row and "0.0346" in row and "0.256" in row
    assert evidence.joint_section(_data(pd.DataFrame())) == []
