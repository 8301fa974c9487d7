# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: replication (.venv)
#     language: python
#     name: replication
# ---

# %% [markdown]
# # 06 · The replication report
#
# Every claim of the paper (and of the authors' notebook log) is measured over seeds and
# given a verdict by the rule in `replication.report` (tested in `tests/test_report.py`).
# The runs come from the sweep cache that notebooks 02–04 filled (missing ones are
# trained here), so this notebook can also run on its own. Writes `results/REPORT.md`
# and a Rerun recording of the learning curve of every cached run of these settings.

# %% tags=["parameters"]
scenario: str = "learnable"  # headline scenario (measured first; added to claim_scenarios)
seeds: list = [0, 1, 2, 3, 4]  # seeds per configuration
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
claim_scenarios: list = ["paper", "original-code", "learnable"]  # every claim is measured in each
min_seed_count: int = 3  # fewer seeds than this make every verdict inconclusive

# %%
import pandas as pd
from IPython.display import Markdown, display

from replication import experiments, paths, recording, report, sweep

sweep.check_parameters(
    scenario=scenario,
    seeds=seeds,
    episodes=episodes,
    iterations=iterations,
    claim_scenarios=claim_scenarios,
    min_seed_count=min_seed_count,
)
measured_in = claim_scenarios if scenario in claim_scenarios else [scenario, *claim_scenarios]

# %% [markdown]
# ## Compute: the claims' runs (cached) and the controllers' rollouts

# %%
claim_tables, training_tables, controller_tables = [], [], []
for sc in measured_in:
    training = sweep.run_sweep(experiments.paper_specs(sc, seeds, episodes, iterations))
    learned = experiments.trained_policies(
        experiments.fig8_dqn_specs(sc, seeds, episodes, iterations)
    )
    rollouts = experiments.controller_rollouts(sc, seeds, iterations, learned=learned)
    claim_tables.append(report.evaluate_claims(training, rollouts, min_seeds=min_seed_count))
    training_tables.append(training)
    controller_tables.append(experiments.rollout_summary(rollouts).assign(scenario=sc))
training = pd.concat(training_tables, ignore_index=True)
controllers = pd.concat(controller_tables, ignore_index=True)

# %% [markdown]
# ## Claims and verdicts

# %%
claims = pd.concat(claim_tables, ignore_index=True)
claims.to_csv(paths.data() / "06_claims.csv", index=False)
claims[
    ["id", "scenario", "figure", "target", "mean", "ci_lo", "ci_hi", "n_seeds", "verdict", "reason"]
]

# %% [markdown]
# ## The report

# %%
cached = sweep.read_all(episodes=episodes, iterations=iterations, seeds=seeds)  # these settings
prov = report.provenance(seeds, sweep.run_info(cached), report.read_pipeline_log())
text = report.build(
    claims,
    training=training,
    controllers=controllers,
    settings={
        "scenarios": measured_in,
        "seeds": seeds,
        "episodes": episodes,
        "iterations": iterations,
    },
    prov=prov,
    figures=sorted(paths.figures().glob("*.png")),
    min_seeds=min_seed_count,
)
report_path = report.write(text)
display(Markdown(text))

# %% [markdown]
# ## Every cached run of these settings: learning curves in one Rerun recording

# %%
with recording.Recording(paths.recordings() / "learning_curves.rrd") as rec:
    logged = rec.learning_curves(sweep.load_table(cached))
logged
