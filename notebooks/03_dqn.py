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
# # 03 · Deep Q network (Figs. 5, 6, 7)
#
# Algorithm 2 with the authors' notebook recipe: pitch in, ReLU hidden layers, one linear
# Q value per wheel velocity out; replay of 1000 with 1000 random pre-fill steps, one
# minibatch of 100 per episode, Adam at 0.01, mean absolute error. Run 1 is 2 × 20 with
# γ = 0.999 and three α (Fig. 6); run 2 is 2 × 40 with γ = 0.9 (Fig. 7; the paper's "both
# curves" are taken as α 0.7, the notebook's, and 0.8). Fig. 5 is drawn from the networks
# these configs build.

# %% tags=["parameters"]
scenario: str = "gazebo"  # registered scenario: gazebo (the authors' world), paper, original-code, learnable, upright-com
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
import pandas as pd

from replication import agents, files, parameters, paths
from replication.analysis import measures
from replication.outputs import figures, recording, video
from replication.paper import experiments, settings
from replication.runs import sweep, trained

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
runs = {
    "run1": settings.DQN_RUN1.but(
        hidden=tuple(run1_hidden), gamma=run1_gamma, alphas=tuple(run1_alphas)
    ),
    "run2": settings.DQN_RUN2.but(
        hidden=tuple(run2_hidden), gamma=run2_gamma, alphas=tuple(run2_alphas)
    ),
}

# %% [markdown]
# ## Fig. 5 — The networks, drawn from the models that are trained

# %%
fig, layers = figures.dqn_architecture(
    {
        f"{name}: {list(s.hidden)}": agents.layer_shapes(s.hidden, len(agents.PAPER_ACTIONS))
        for name, s in runs.items()
    },
    scenario,
)
figures.show(fig, "fig5_dqn_architecture", layers)
layers

# %% [markdown]
# ## Compute: both runs' sweeps (cached)

# %%
specs = {
    name: experiments.specs(s, scenario, seeds, episodes, iterations) for name, s in runs.items()
}
tables = {name: sweep.run_sweep(specs[name]) for name in runs}
for name, table in tables.items():
    files.write_table(table, paths.data() / f"03_dqn_{name}_episodes.parquet")
measures.run_summary(pd.concat(tables.values(), ignore_index=True))

# %% [markdown]
# ## The trained agents that ship, one per seed, into `results/trained/`: run 1 at α 0.65
# (the curve Fig. 6 singles out) and run 2 at α 0.7 (the authors' notebook's)

# %%
shipped = {"dqn-2x20": ("run1", 0.65), "dqn-2x40": ("run2", 0.7)}
for name, (run, alpha) in shipped.items():
    for spec in specs[run]:
        if spec.agent.alpha == alpha:
            trained.save_trained(name, spec)

# %% [markdown]
# ## Fig. 6 — three α with γ 0.999 (run 1); Fig. 7 — the new architecture (run 2)
#
# Each as run and with the authors' moving average.

# %%
for name, s in runs.items():
    for suffix, window in (("", None), ("_moving_average", moving_average or None)):
        fig, summary, per_seed = figures.rewards_vs_episodes(
            tables[name],
            hue="alpha",
            title=s.caption,
            cap=iterations,
            moving_average=window,
            figure=s.figure,
        )
        figures.show(fig, s.stem + suffix, summary, per_seed)
    fig, estimates, outcomes = figures.final_scores(tables[name], hue="alpha", figure=s.figure)
    figures.show(fig, s.stem + "_aggregate", estimates, outcomes)

# %% [markdown]
# ## Rerun recordings: greedy rollouts with their Q values; the learning curves apart

# %%
recorded = [s for name in runs for s in specs[name] if s.seed in seeds[:recorded_count]]
with recording.Recording(paths.recordings() / "03_dqn.rrd") as rec:
    greedy = recording.greedy_rollouts(rec, recorded)
with recording.Recording(paths.recordings() / "03_dqn_learning_curves.rrd") as rec:
    for table in tables.values():
        rec.learning_curves(table)
recording.greedy_summary(greedy)

# %% [markdown]
# ## A video of each network's greedy policy: its first α, the first seed (MuJoCo's renderer)

# %%
[video.greedy_video(next(s for s in specs[name] if s.seed == seeds[0])) for name in runs]
