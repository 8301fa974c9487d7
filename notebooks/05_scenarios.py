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
# # 05 · The same learners under every scenario, and the ablation of `learnable`
#
# `paper` is the paper's text and the URDF as written, `original-code` what the authors'
# code did (quaternion-y pitch and its limit), `learnable` the smallest set of documented
# deviations under which the learners balance. The ablation starts from `scenario` (default
# `learnable`) and sets each of its deviations (`scenarios.LEARNABLE_DEVIATIONS`) back to
# the paper's value in turn, so each deviation's effect is measured on its own.

# %% tags=["parameters"]
scenario: str = "learnable"  # the scenario the ablation starts from
seeds: list = [0, 1, 2, 3, 4]  # one training run per seed, learner and variant
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
compared_scenarios: list = []  # registered scenarios to compare (empty: all of them)
with_ablations: bool = True  # add the one-deviation-off variants of `scenario`
moving_average: int = 100  # the authors' smoothing window (0: off)

# %%
from replication import figures, parameters, paths, recording, scenarios
from replication.analysis import measures
from replication.paper import experiments

parameters.check(
    scenario=scenario,
    seeds=seeds,
    episodes=episodes,
    iterations=iterations,
    compared_scenarios=compared_scenarios,
    with_ablations=with_ablations,
    moving_average=moving_average,
)
scenarios.LEARNABLE_DEVIATIONS

# %% [markdown]
# ## Compute: every learner under every variant (cached)

# %%
table = experiments.run_scenarios(
    compared_scenarios, seeds, episodes, iterations, with_ablations=with_ablations, base=scenario
)
table.to_parquet(paths.data() / "05_scenarios_episodes.parquet", index=False)
summary = measures.run_summary(table)
summary.to_csv(paths.data() / "05_scenarios_summary.csv", index=False)
summary

# %% [markdown]
# ## Rewards vs episodes, per learner (rows) and scenario variant (columns)

# %%
for suffix, window in (("", None), ("_moving_average", moving_average or None)):
    fig, curves, per_seed = figures.rewards_grid(
        table, row="learner", col="variant", moving_average=window
    )
    figures.show(fig, "fig_scenarios" + suffix, curves, per_seed)

# %% [markdown]
# ## Rerun recording of the learning curves

# %%
with recording.Recording(paths.recordings() / "05_scenarios.rrd") as rec:
    logged = rec.learning_curves(table, group=("learner", "variant"))
logged
