# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     notebook_metadata_filter: language_info
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: replication (.venv)
#     language: python
#     name: replication
#   language_info:
#     codemirror_mode:
#       name: ipython
#       version: 3
#     file_extension: .py
#     mimetype: text/x-python
#     name: python
#     nbconvert_exporter: python
#     pygments_lexer: ipython3
#     version: 3.11.7
# ---


# %% [markdown]
# # 07 · The replication report
#
# Every claim of the paper (and of the authors' notebook log) is measured over seeds and
# given a verdict by the rule in `replication.analysis.stats` (tested in
# `tests/test_report.py`), in every scenario of `claim_scenarios`. Nothing is trained
# here: the runs come from the run store that notebooks 02-05 filled, the controllers'
# rollouts from the files notebook 04 wrote, the evidence from notebooks 06 and 08. Writes
# `results/REPORT.md` and a Rerun recording of the learning curve of every stored run of
# these settings.

# %% tags=["parameters"]
scenario: str = "gazebo"  # the primary scenario (measured first; added to claim_scenarios)
seeds: list = [0, 1, 2, 3, 4]  # seeds per configuration
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
claim_scenarios: list = ["gazebo", "paper", "original-code", "learnable"]  # claims measured in each
ablation_bases: list = ["gazebo", "learnable"]  # the ablations whose effects the report states
min_seed_count: int = 3  # fewer seeds than this make every verdict inconclusive

# %%
import pandas as pd
from IPython.display import Markdown, display

from replication import evidence, files, parameters, paths
from replication.analysis import measures
from replication.outputs import provenance, recording, report
from replication.paper import experiments, settings, verdicts
from replication.runs import store

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
measured_in = claim_scenarios if scenario in claim_scenarios else [scenario, *claim_scenarios]
paper_settings = (episodes, iterations, len(seeds)) == (settings.EPISODES, settings.ITERATIONS, 5)

# %% [markdown]
# ## Read: the claims' runs (stored by 02, 03, 05), the controllers' rollouts (04), the evidence (06, 08)

# %%
claim_tables, training_tables, controller_tables = [], [], []
for sc in measured_in:
    training = store.load_table(experiments.paper_specs(sc, seeds, episodes, iterations))
    rollouts = experiments.fig8_rollouts(sc, seeds, episodes, iterations)
    claim_tables.append(
        verdicts.evaluate_claims(
            training, rollouts, min_seeds=min_seed_count, iterations=iterations
        )
    )
    training_tables.append(training)
    controller_tables.append(experiments.rollout_summary(rollouts).assign(scenario=sc))
claims = pd.concat(claim_tables, ignore_index=True)
files.write_table(claims, paths.data() / "07_claims.csv")
ablations = {
    base: measures.run_summary(
        experiments.run_scenarios([base], seeds, episodes, iterations, bases=[base], compute=False)
    )
    for base in ablation_bases
}
claims[["id", "scenario", "target", "mean", "ci_lo", "ci_hi", "n_seeds", "verdict", "reason"]]

# %% [markdown]
# ## The report

# %%
stored = store.read_all(episodes=episodes, iterations=iterations, seeds=seeds)  # these settings
data = report.ReportData(
    claims=claims,
    settings={
        "scenario": scenario,
        "seeds": seeds,
        "episodes": episodes,
        "iterations": iterations,
        "quick": not paper_settings,
    },
    **report.evidence_tables(),
    ablations=ablations,
    timing=evidence.timing_table(),
    controllers=pd.concat(controller_tables, ignore_index=True),
    training=pd.concat(training_tables, ignore_index=True),
    prov=provenance.provenance(seeds, store.run_info(stored), provenance.read_pipeline_log()),
    figures=sorted(paths.figures().glob("*.png")),
)
text = report.build(data)
report_path = report.write(text)
display(Markdown(text))

# %% [markdown]
# ## Every stored run of these settings: learning curves in one Rerun recording

# %%
with recording.Recording(paths.recordings() / "learning_curves.rrd") as rec:
    logged = rec.learning_curves(store.load_table(stored))
logged
