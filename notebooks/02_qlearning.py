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
# # 02 · Tabular Q-learning (Fig. 4)
#
# Algorithm 1 of the paper: pitch in 20 bins over ±10°, the 10 wheel velocities, penalty
# −100, for three learning rates α and γ = 0.999. Each (α, seed) is one cached run of the
# sweep; the figure is drawn from the tidy per-episode table, the mean over seeds with a 95 %
# bootstrap interval and every seed's curve faint.

# %% tags=["parameters"]
scenario: str = "learnable"  # registered scenario: paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # one training run per seed and alpha
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
alphas: list = [0.7, 0.65, 0.8]  # learning rates of Fig. 4 (paper: 0.7, 0.65, 0.8)
gamma: float = 0.999  # discount (paper: 0.999)
moving_average: int = 100  # the authors' smoothing window for the second panel (0: off)
recorded_count: int = 2  # seeds per alpha whose greedy rollout goes into the Rerun recording

# %%
from IPython.display import Image, display

from replication import experiments, figures, paths, recording, report, sweep

sweep.check_parameters(
    scenario=scenario,
    seeds=seeds,
    episodes=episodes,
    iterations=iterations,
    alphas=alphas,
    gamma=gamma,
    moving_average=moving_average,
    recorded_count=recorded_count,
)

# %% [markdown]
# ## Compute: the sweep (cached; only missing runs are trained)

# %%
specs = experiments.qlearning_specs(scenario, seeds, episodes, iterations, alphas, gamma)
table = sweep.run_sweep(specs)
table.to_parquet(paths.data() / "02_qlearning_episodes.parquet", index=False)
report.run_summary(table)

# %% [markdown]
# ## Fig. 4 — Rewards for different α

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(table, hue="alpha", cap=iterations)
fig4 = figures.save(fig, "fig4_qlearning", summary, per_seed)
display(Image(filename=fig4["png"]))

# %% [markdown]
# The same runs with the authors' 100-episode moving average.

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(
    table, hue="alpha", cap=iterations, moving_average=moving_average or None
)
fig4_ma = figures.save(fig, "fig4_qlearning_moving_average", summary, per_seed)
display(Image(filename=fig4_ma["png"]))

# %% [markdown]
# ## Rerun recording: greedy rollouts of the trained tables, and the learning curves

# %%
recorded = [s for s in specs if s.seed in seeds[:recorded_count]]
with recording.Recording(paths.recordings() / "02_qlearning.rrd") as rec:
    greedy = recording.greedy_rollouts(rec, recorded)
    rec.learning_curves(table)
greedy.groupby(["policy", "seed"])["reward"].sum().rename("iterations held")
