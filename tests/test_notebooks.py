"""Every notebook executes under papermill with tiny parameters and writes its figures and data.

The notebooks run in order in one temporary results tree (``REPLICATION_RESULTS``), so later
notebooks find earlier runs in the cache, as in ``make replicate``; under pytest-xdist they
stay together on one worker (``xdist_group``, run with ``--dist loadgroup``). Runs train in-process
(``REPLICATION_WORKERS=1``): for runs this small, worker start-up would dominate.
"""

from __future__ import annotations

import ast
import json
import os

import jupytext
import pandas as pd
import pytest

from replication import paths, pipeline
from replication.outputs import recording
from replication.paper import experiments, settings
from replication.world import scenarios

pytestmark = pytest.mark.xdist_group("notebooks")

TINY = {"scenario": "gazebo", "seeds": [0], "episodes": 3, "iterations": 100}
#: Per notebook, on top of TINY. 06 matches the registered scenarios only (5 variants, not
#: 14: its 30 seeds per variant are the suite's longest run; gazebo's mechanisms are more
#: variants of the same code, matched by every `make replicate`).
EXTRA = {"06_authors_world": {"ablation_bases": []}}
NOTEBOOKS = pipeline.NOTEBOOKS
REQUIRED = ("scenario", "seeds", "episodes", "iterations")


def _fig(name: str, data: bool = True, seeds: bool = False) -> list[str]:
    out = [f"figures/{name}.png", f"figures/{name}.pdf"]
    if data:
        out.append(f"figures/{name}.csv")
    if seeds:
        out.append(f"figures/{name}.seeds.parquet")
    return out


OUTPUTS = {
    "01_robot_model": [
        *_fig("fig1_model_block_diagram"),
        *_fig("fig2_mujoco_model"),
        *_fig("fig3_controller_block_diagram"),
    ],
    "02_qlearning": [
        *_fig("fig4_qlearning", seeds=True),
        *_fig("fig4_qlearning_moving_average", seeds=True),
        *_fig("fig4_qlearning_cap200", seeds=True),
        *_fig("fig4_qlearning_aggregate", seeds=True),
        "data/02_qlearning_episodes.parquet",
        "data/02_qlearning_capped_episodes.parquet",
        "recordings/02_qlearning.rrd",
        "recordings/02_qlearning.rbl",  # its blueprint
        "recordings/02_qlearning_learning_curves.rrd",
        "recordings/02_qlearning_learning_curves.rbl",
        "videos/qlearning_alpha_0.7_gazebo_seed0.mp4",  # the first alpha's greedy policy
        "trained/qlearning-a0.7/seed-0/state.npz",  # the agents that ship
        "trained/qlearning-a0.8/seed-0/config.json",
    ],
    "03_dqn": [
        *_fig("fig5_dqn_architecture"),
        *_fig("fig6_dqn_run1", seeds=True),
        *_fig("fig7_dqn_run2", seeds=True),
        *_fig("fig7_dqn_run2_moving_average", seeds=True),
        *_fig("fig7_dqn_run2_aggregate", seeds=True),
        "data/03_dqn_run1_episodes.parquet",
        "recordings/03_dqn.rrd",
        "recordings/03_dqn.rbl",  # its blueprint
        "recordings/03_dqn_learning_curves.rrd",
        "recordings/03_dqn_learning_curves.rbl",
        "videos/dqn_20x20_gamma_0.999_alpha_0.65_gazebo_seed0.mp4",  # each network's
        "videos/dqn_40x40_gamma_0.9_alpha_0.7_gazebo_seed0.mp4",
        "trained/dqn-2x20/seed-0/state.pt",  # the agents that ship
        "trained/dqn-2x40/seed-0/config.json",
    ],
    "04_controllers": [
        *_fig("fig8_controllers", seeds=True),
        *_fig("fig8_controllers_upright-com", seeds=True),
        "data/04_rollouts_gazebo.parquet",
        "data/04_rollouts_learnable.parquet",
        "data/04_rollouts_paper.parquet",
        "data/04_rollouts_original-code.parquet",
        "data/04_rollouts_upright-com.parquet",
        "data/04_controllers_summary.csv",
        "recordings/04_controllers.rrd",
        "recordings/04_controllers.rbl",  # its blueprint
    ],
    "05_scenarios": [
        *_fig("fig_scenarios", seeds=True),
        *_fig("fig_ablation_gazebo", seeds=True),
        *_fig("fig_ablation_learnable", seeds=True),
        *_fig("fig_ablation_gazebo_aggregate", seeds=True),
        "data/05_scenarios_episodes.parquet",
        "data/05_scenarios_summary.csv",
        "recordings/05_scenarios.rrd",
        "recordings/05_scenarios.rbl",  # its blueprint
        "recordings/05_scenarios_learning_curves.rrd",
        "recordings/05_scenarios_learning_curves.rbl",
    ],
    "06_authors_world": [
        *_fig("fig_authors_prefill"),
        *_fig("fig_authors_log"),
        *_fig("fig_authors_latency_gazebo"),
        "data/06_prefill_values.parquet",
        "data/06_log_values.parquet",
        "data/06_match.csv",
        "data/06_match_headline.json",
        "data/06_joint_log.csv",
        "data/06_draw_rates.csv",
    ],
    "07_report": [
        "REPORT.md",
        "data/07_claims.csv",
        "recordings/learning_curves.rrd",
        "recordings/learning_curves.rbl",
    ],
    "08_inference": [
        *_fig("fig_posterior"),
        *_fig("fig_posterior_predictive"),
        "data/08_posterior.parquet",
        "data/08_posterior_summary.csv",
        "data/08_predictive.csv",
        "data/08_abc_generations.csv",
    ],
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    saved = {k: os.environ.get(k) for k in (paths.RESULTS_ENV, "REPLICATION_WORKERS")}
    os.environ[paths.RESULTS_ENV] = str(root)
    os.environ["REPLICATION_WORKERS"] = "1"
    yield root
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _cells(name: str):
    return jupytext.read(paths.NOTEBOOKS / f"{name}.py").cells


# --- static checks: thin notebooks -----------------------------------------------------------
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_is_thin(name):
    cells = _cells(name)
    tagged = [c for c in cells if "parameters" in c.metadata.get("tags", [])]
    assert len(tagged) == 1, "exactly one parameters cell"
    params = {}
    for node in ast.parse(tagged[0].source).body:
        assert isinstance(node, ast.AnnAssign), (
            f"parameters cell: only annotated literals ({ast.dump(node)})"
        )
        params[node.target.id] = ast.literal_eval(node.value)  # raises unless a literal
    assert set(REQUIRED) <= set(params)
    assert params["scenario"] in scenarios.names()
    for line in tagged[0].source.splitlines():
        assert "#" in line, f"parameter without a comment: {line}"
    for cell in cells:
        if cell.cell_type != "code":
            continue
        for node in ast.walk(ast.parse(cell.source)):
            assert not isinstance(
                node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)
            ), f"{name}: definitions belong in the package"
    # The cell after the parameters validates them through the package.
    after = cells[cells.index(tagged[0]) + 1].source
    assert "parameters.check(" in after


def _defaults(name: str) -> dict:
    cell = next(c for c in _cells(name) if "parameters" in c.metadata.get("tags", []))
    return {n.target.id: ast.literal_eval(n.value) for n in ast.parse(cell.source).body}


def test_notebook_defaults_are_the_papers_settings():
    """The parameters cells repeat the settings as literals (papermill needs them): the
    same values as :mod:`replication.paper.settings`, the one definition."""
    for name in NOTEBOOKS:
        d = _defaults(name)
        assert d["episodes"] == settings.EPISODES and d["iterations"] == settings.ITERATIONS
    q = _defaults("02_qlearning")
    assert tuple(q["alphas"]) == settings.FIG4_QLEARNING.alphas
    assert q["gamma"] == settings.FIG4_QLEARNING.gamma
    d = _defaults("03_dqn")
    for run, s in (("run1", settings.DQN_RUN1), ("run2", settings.DQN_RUN2)):
        assert tuple(d[f"{run}_hidden"]) == s.hidden and d[f"{run}_gamma"] == s.gamma
        assert tuple(d[f"{run}_alphas"]) == s.alphas


# --- execution -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes_and_writes_its_outputs(name, results):
    out = pipeline.execute(name, {**TINY, **EXTRA.get(name, {})}, stream=False, timeout=600)
    assert out == results / "notebooks" / f"{name}.ipynb"
    nb = json.loads(out.read_text())
    errors = [
        o for c in nb["cells"] for o in c.get("outputs", []) if o.get("output_type") == "error"
    ]
    assert not errors
    missing = [p for p in OUTPUTS[name] if not (results / p).is_file()]
    assert not missing, f"{name} did not write {missing}"
    for p in OUTPUTS[name]:
        assert (results / p).stat().st_size > 0
    # The numbers behind the figures.
    if name == "02_qlearning":
        table = pd.read_parquet(results / "data/02_qlearning_episodes.parquet")
        assert len(table) == 3 * 1 * 3  # alphas x seeds x episodes
        assert sorted(table["alpha"].unique()) == [0.65, 0.7, 0.8]
        assert (table["length"] <= 100).all() and (table["max_iterations"] == 100).all()
        fig4 = pd.read_csv(results / "figures/fig4_qlearning.csv")
        assert list(fig4.columns) == [
            "alpha",
            "scenario",
            "episode",
            "iqm",
            "iqm_lo",
            "iqm_hi",
            "mean",
            "median",
            "n_seeds",
        ]
        assert (fig4["scenario"] == "gazebo").all()
        merged = fig4.merge(table, on=["alpha", "episode"])
        assert (merged["iqm"] == merged["return"]).all()  # one seed: the IQM is the run
        assert (merged["mean"] == merged["return"]).all()
    if name == "04_controllers":
        summary = pd.read_csv(results / "data/04_controllers_summary.csv")
        assert {"PID", "fuzzy P", "LQR (authors)"} <= set(summary["controller"])
        assert any(c.startswith("DQN") for c in summary["controller"])
        assert (summary["iterations"] <= 100).all()
        # What the report reads: the rollouts of each scenario, with their settings.
        for sc in ("gazebo", "paper", "original-code", "learnable"):
            saved = experiments.saved_fig8(sc, TINY["seeds"], TINY["episodes"], 100)
            assert saved is not None and any(c.startswith("DQN") for c in saved["controller"])
    if name == "05_scenarios":
        table = pd.read_parquet(results / "data/05_scenarios_episodes.parquet")
        variants = experiments.scenario_variants([], ("gazebo", "learnable"))
        assert set(table["variant"]) == set(variants)
        assert table["learner"].nunique() == len(experiments.SCENARIO_LEARNERS)
        ablated = table[~table["variant"].isin(scenarios.names())]
        assert set(ablated["learner"]) == set(experiments.ABLATION_LEARNERS)
        # The recording holds a greedy rollout per learner and variant, not only curves.
        rrd = results / "recordings/05_scenarios.rrd"
        for learner, variant in (
            (list(experiments.SCENARIO_LEARNERS)[0], "gazebo"),
            (list(experiments.ABLATION_LEARNERS)[1], "learnable, command_hold as paper"),
        ):
            held = recording.read_scalars(rrd, recording.entity_name(f"{learner}/{variant}/reward"))
            assert 1 <= len(held) <= 100
    if name == "06_authors_world":
        match_rows = pd.read_csv(results / "data/06_match.csv")
        assert set(match_rows["variant"]) == set(experiments.scenario_variants([], ()))
        gz = match_rows[
            (match_rows["variant"] == "gazebo") & (match_rows["fingerprint"] == "quantum")
        ]
        assert gz["median"].iloc[0] == pytest.approx(4.34e-4, rel=0.05)
        joint = pd.read_csv(results / "data/06_joint_log.csv")
        from replication.paper import draws

        assert (joint["seeds"] <= len(draws.SEEDS)).all()  # each seed counted once
    if name == "07_report":
        body = (results / "REPORT.md").read_text()
        assert body.splitlines()[2].startswith("> **Smoke test")  # other settings: a banner
        assert "| Q1 | Q-learning, α 0.7: reaches the maximum" in body  # the claim table
        matched = pd.read_csv(results / "data/06_match.csv")["variant"].unique()
        assert all(f"| `{v}` |" in body for v in matched)  # every variant 06 matched
        assert "## The authors' output as evidence" in body
        claims = pd.read_csv(results / "data/07_claims.csv")
        assert set(claims["verdict"]) == {"inconclusive"}  # one seed decides nothing
    if name == "08_inference":
        from replication.paper import inference  # imports pyabc: only here

        post = pd.read_parquet(results / "data/08_posterior.parquet")
        assert list(post.columns) == [*inference.PARAMETERS, "weight"]
        assert len(post) == inference.QUICK.population  # TINY's 3 episodes: the QUICK budget
        assert post["weight"].sum() == pytest.approx(1.0)
        summary = pd.read_csv(results / "data/08_posterior_summary.csv")
        assert list(summary["parameter"]) == list(inference.PARAMETERS)
        assert (summary["ci_lo"] <= summary["median"]).all()
        assert (summary["median"] <= summary["ci_hi"]).all()
        pred = pd.read_csv(results / "data/08_predictive.csv")
        assert set(pred["statistic"]) == set(inference.STATISTICS)
        assert (pred["draws"] <= inference.QUICK.draws).all()
        assert pred["percentile"].between(0, 100).all()


@pytest.mark.parametrize(
    "name, bad, needle",
    [
        ("02_qlearning", {"alphas": [0.7, 1.5]}, "parameter 'alphas' is [0.7, 1.5]"),
        ("03_dqn", {"seeds": []}, "parameter 'seeds' is []"),
        # What `papermill -p seeds '[0, 0]'` passes: text, parsed in the kernel, then checked.
        ("02_qlearning", {"seeds": "[0, 0]"}, "parameter 'seeds' is [0, 0]"),
    ],
)
def test_bad_parameter_fails_at_the_top(name, bad, needle, results, tmp_path):
    import papermill

    with pytest.raises(papermill.PapermillExecutionError) as err:
        pipeline.execute(name, {**TINY, **bad}, output_dir=tmp_path, stream=False, timeout=300)
    assert needle in str(err.value)
    nb = json.loads((tmp_path / f"{name}.ipynb").read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    failed = [
        i
        for i, c in enumerate(code)
        if any(o.get("output_type") == "error" for o in c.get("outputs", []))
    ]
    injected = next(
        i for i, c in enumerate(code) if "injected-parameters" in c["metadata"].get("tags", [])
    )
    assert failed == [injected + 1]  # the validation cell, before any computation


def test_papermill_itself_refuses_an_undeclared_parameter(results, tmp_path):
    """Run by papermill directly (not the pipeline, which refuses it before starting a
    kernel), a typo such as ``alpah`` fails in the validation cell instead of being
    ignored with a warning while the default is used."""
    import papermill

    ipynb = tmp_path / "02.ipynb"
    jupytext.write(jupytext.read(paths.NOTEBOOKS / "02_qlearning.py"), ipynb, fmt="ipynb")
    with pytest.raises(papermill.PapermillExecutionError) as err:
        papermill.execute_notebook(
            str(ipynb),
            str(tmp_path / "out.ipynb"),
            parameters={**TINY, "seeds": "[0]", "alpah": 0.5},
            kernel_name=pipeline.kernel_name(),
            progress_bar=False,
            cwd=str(paths.NOTEBOOKS),
        )
    assert "unknown parameter(s) 'alpah'; allowed: alphas, episodes" in str(err.value)
