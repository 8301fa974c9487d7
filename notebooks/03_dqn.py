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
# # 03 · Deep Q network (Figs. 5, 6, 7)
#
# Algorithm 2 with the authors' notebook recipe: pitch in, ReLU hidden layers, one linear
# Q value per wheel velocity out; replay of 1000 with 1000 random pre-fill steps, one
# minibatch of 100 per episode, Adam at 0.01, mean absolute error. Run 1 is 2 × 20 with
# γ = 0.999 and three α (Fig. 6); run 2 is 2 × 40 with γ = 0.9 (Fig. 7; the paper's "both
# curves" are taken as α 0.7, the notebook's, and 0.8). Fig. 5 is drawn from the networks
# these configs build.

# %% tags=["parameters"]
scenario: str = "learnable"  # registered scenario: paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # one training run per seed and alpha
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
run1_hidden: list = [20, 20]  # Fig. 6 hidden ReLU widths (paper: 2 x 20)
run1_gamma: float = 0.999  # Fig. 6 discount (paper: 0.999)
run1_alphas: list = [0.65, 0.7, 0.8]  # Fig. 6 alphas (paper: 0.65, 0.7, 0.8)
run2_hidden: list = [40, 40]  # Fig. 7 hidden ReLU widths (paper: 2 x 40)
run2_gamma: float = 0.9  # Fig. 7 discount (paper: 0.9)
run2_alphas: list = [0.7, 0.8]  # Fig. 7 alphas ("both curves"; notebook: 0.7)
moving_average: int = 100  # the authors' smoothing window (0: off)
recorded_count: int = 2  # seeds per configuration whose greedy rollout is recorded

# %%
from IPython.display import Image, display

from replication import agents, experiments, figures, paths, recording, report, sweep

sweep.check_parameters(
    scenario=scenario,
    seeds=seeds,
    episodes=episodes,
    iterations=iterations,
    run1_hidden=run1_hidden,
    run1_gamma=run1_gamma,
    run1_alphas=run1_alphas,
    run2_hidden=run2_hidden,
    run2_gamma=run2_gamma,
    run2_alphas=run2_alphas,
    moving_average=moving_average,
    recorded_count=recorded_count,
)

# %% [markdown]
# ## Fig. 5 — The networks, drawn from the models that are trained

# %%
fig, layers = figures.dqn_architecture(
    {
        f"run 1: {run1_hidden}": agents.DQNConfig(hidden=tuple(run1_hidden)),
        f"run 2: {run2_hidden}": agents.DQNConfig(hidden=tuple(run2_hidden)),
    }
)
fig5 = figures.save(fig, "fig5_dqn_architecture", layers)
display(Image(filename=fig5["png"]))
layers

# %% [markdown]
# ## Compute: both runs' sweeps (cached)

# %%
run1_specs = experiments.dqn_specs(
    scenario, seeds, episodes, iterations, run1_alphas, run1_hidden, run1_gamma
)
run2_specs = experiments.dqn_specs(
    scenario, seeds, episodes, iterations, run2_alphas, run2_hidden, run2_gamma
)
run1 = sweep.run_sweep(run1_specs)
run2 = sweep.run_sweep(run2_specs)
run1.to_parquet(paths.data() / "03_dqn_run1_episodes.parquet", index=False)
run2.to_parquet(paths.data() / "03_dqn_run2_episodes.parquet", index=False)
report.run_summary(run1)

# %%
report.run_summary(run2)

# %% [markdown]
# ## Fig. 6 — Rewards for three different α with γ 0.999

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(
    run1, hue="alpha", title="Rewards for three different αs with γ 0.999", cap=iterations
)
fig6 = figures.save(fig, "fig6_dqn_run1", summary, per_seed)
display(Image(filename=fig6["png"]))

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(
    run1,
    hue="alpha",
    title="Rewards for three different αs with γ 0.999",
    cap=iterations,
    moving_average=moving_average or None,
)
fig6_ma = figures.save(fig, "fig6_dqn_run1_moving_average", summary, per_seed)
display(Image(filename=fig6_ma["png"]))

# %% [markdown]
# ## Fig. 7 — Rewards vs Episodes for the new architecture

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(
    run2, hue="alpha", title="Rewards vs Episodes for New Architecture", cap=iterations
)
fig7 = figures.save(fig, "fig7_dqn_run2", summary, per_seed)
display(Image(filename=fig7["png"]))

# %%
fig, summary, per_seed = figures.rewards_vs_episodes(
    run2,
    hue="alpha",
    title="Rewards vs Episodes for New Architecture",
    cap=iterations,
    moving_average=moving_average or None,
)
fig7_ma = figures.save(fig, "fig7_dqn_run2_moving_average", summary, per_seed)
display(Image(filename=fig7_ma["png"]))

# %% [markdown]
# ## Rerun recording: greedy rollouts with their Q values, and the learning curves

# %%
recorded = [s for s in run1_specs + run2_specs if s.seed in seeds[:recorded_count]]
with recording.Recording(paths.recordings() / "03_dqn.rrd") as rec:
    greedy = recording.greedy_rollouts(rec, recorded)
    rec.learning_curves(run1)
    rec.learning_curves(run2)
greedy.groupby(["policy", "seed"])["reward"].sum().rename("iterations held")
