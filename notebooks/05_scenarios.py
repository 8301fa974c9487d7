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
# # 05 · The same learners under every scenario, and the ablations of `gazebo` and `learnable`
#
# `gazebo` is the world the authors' experiments ran in, rebuilt from their code; `paper`
# the paper's text and the URDF as written, with free dynamics; `original-code` an
# ablation (the authors' reading, free dynamics, no hold); `learnable` the smallest set of
# documented deviations from `paper` under which the learners balance. Each ablation starts
# from one of `ablation_bases` and sets each of its mechanisms (`scenarios.ABLATIONS`)
# back to the paper's value in turn, so each one's effect is measured on its own: for
# `gazebo`, which mechanism makes the paper's results possible.

# %% tags=["parameters"]
scenario: str = "gazebo"  # the headline scenario (the pipeline passes it; every scenario is run)
seeds: list = [0, 1, 2, 3, 4]  # one training run per seed, learner and variant
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
compared_scenarios: list = []  # registered scenarios to compare (empty: all of them)
ablation_bases: list = ["gazebo", "learnable"]  # scenarios whose mechanisms are undone in turn
claim_scenarios: list = ["gazebo", "paper", "original-code", "learnable"]  # the claims' worlds
moving_average: int = 100  # the authors' smoothing window (0: off)
recorded_count: int = 1  # seeds per learner and variant rolled out in the recording

# %%
from replication import files, parameters, paths
from replication.analysis import measures
from replication.outputs import figures, recording
from replication.paper import experiments
from replication.runs import sweep
from replication.world import scenarios

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
{base: scenarios.ABLATIONS[base] for base in ablation_bases}

# %% [markdown]
# ## Compute: every learner under every variant (cached)

# %%
table = experiments.run_scenarios(
    compared_scenarios, seeds, episodes, iterations, bases=ablation_bases
)
files.write_table(table, paths.data() / "05_scenarios_episodes.parquet")
summary = measures.run_summary(table)
files.write_table(summary, paths.data() / "05_scenarios_summary.csv")
summary

# %% [markdown]
# ## Compute: the paper's runs (Figs. 4, 6, 7) in every scenario the report judges its claims in

# %%
for sc in claim_scenarios:
    sweep.run_sweep(experiments.paper_specs(sc, seeds, episodes, iterations))

# %% [markdown]
# ## Rewards vs episodes, per learner (rows) and variant (columns; more than six variants are rows instead): the registered scenarios, then each ablation

# %%
groups = {"fig_scenarios": [v for v in dict.fromkeys(table["variant"]) if v in scenarios.names()]}
groups.update(
    {f"fig_ablation_{base}": list(experiments.ablations(base)) for base in ablation_bases}
)
for stem, variants in groups.items():
    for suffix, window in (("", None), ("_moving_average", moving_average or None)):
        fig, curves, per_seed = figures.rewards_grid(
            table[table["variant"].isin(variants)],
            row="learner",
            col="variant",
            moving_average=window,
        )
        figures.show(fig, stem + suffix, curves, per_seed)
    fig, estimates, outcomes = figures.final_scores_grid(
        table[table["variant"].isin(variants)], row="learner", col="variant"
    )
    figures.show(fig, stem + "_aggregate", estimates, outcomes)

# %% [markdown]
# ## Rerun recordings: a greedy rollout of each learner under each variant; the learning curves apart
#
# One tab per learner, in it one tab per variant (the runs are the cached ones above).

# %%
recorded = [
    (spec, f"{learner}/{variant}")
    for spec, learner, variant in experiments.scenario_specs(
        compared_scenarios, seeds, episodes, iterations, bases=ablation_bases
    )
    if spec.seed in seeds[:recorded_count]
]
with recording.Recording(paths.recordings() / "05_scenarios.rrd") as rec:
    greedy = recording.greedy_rollouts(
        rec, [spec for spec, _ in recorded], names=[name for _, name in recorded]
    )
with recording.Recording(paths.recordings() / "05_scenarios_learning_curves.rrd") as rec:
    logged = rec.learning_curves(table, group=("learner", "variant"))
recording.greedy_summary(greedy)
