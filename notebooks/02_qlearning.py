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
# # 02 · Tabular Q-learning (Fig. 4)
#
# Algorithm 1 of the paper: pitch in 20 bins over ±10°, the 10 wheel velocities, penalty
# −100, for three learning rates α and γ = 0.999. Each (α, seed) is one cached run of the
# sweep; the figure is drawn from the tidy per-episode table. The paper writes Q-learning's
# maximum accumulated reward as 200, not the 2000 of its iteration cap, so the same runs
# are made again capped at `written_maximum` iterations.

# %% tags=["parameters"]
scenario: str = "gazebo"  # registered scenario: gazebo (the authors' world), paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # one training run per seed and alpha
episodes: int = 1500  # training episodes per run (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
alphas: list = [0.7, 0.65, 0.8]  # learning rates of Fig. 4 (paper: 0.7, 0.65, 0.8)
gamma: float = 0.999  # discount (paper: 0.999)
moving_average: int = 100  # the authors' smoothing window for the second panel (0: off)
recorded_count: int = 2  # seeds per alpha whose greedy rollout goes into the Rerun recording
written_maximum_iterations: int = 200  # the maximum the paper writes for Q-learning (tex line 74)

# %%
from replication import files, parameters, paths
from replication.analysis import measures
from replication.outputs import figures, recording, video
from replication.paper import experiments, settings
from replication.runs import sweep, trained

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
setting = settings.FIG4_QLEARNING.but(alphas=tuple(alphas), gamma=gamma)

# %% [markdown]
# ## Compute: the sweep (cached; only missing runs are trained)

# %%
specs = experiments.specs(setting, scenario, seeds, episodes, iterations)
table = sweep.run_sweep(specs)
files.write_table(table, paths.data() / "02_qlearning_episodes.parquet")
measures.run_summary(table)

# %% [markdown]
# ## The trained agents that ship: α 0.7 and 0.8, one per seed, into `results/trained/`
# (`from replication.agents import load_trained; load_trained("qlearning-a0.7", seed=0)`)

# %%
for spec in specs:
    if spec.agent.alpha in (0.7, 0.8):
        trained.save_trained(f"qlearning-a{spec.agent.alpha:g}", spec)

# %% [markdown]
# ## Fig. 4 — Rewards for different α, as run and with the authors' moving average

# %%
for suffix, window in (("", None), ("_moving_average", moving_average or None)):
    fig, summary, per_seed = figures.rewards_vs_episodes(
        table,
        hue="alpha",
        title=setting.caption,
        cap=iterations,
        moving_average=window,
        figure=setting.figure,
    )
    figures.show(fig, setting.stem + suffix, summary, per_seed)
fig, estimates, outcomes = figures.final_scores(table, hue="alpha", figure=setting.figure)
figures.show(fig, setting.stem + "_aggregate", estimates, outcomes)

# %% [markdown]
# ## Fig. 4 again, with every episode capped at the written maximum (200 iterations)

# %%
capped = sweep.run_sweep(
    experiments.specs(setting, scenario, seeds, episodes, written_maximum_iterations)
)
files.write_table(capped, paths.data() / "02_qlearning_capped_episodes.parquet")
fig, summary, per_seed = figures.rewards_vs_episodes(
    capped,
    hue="alpha",
    title=setting.caption,
    cap=written_maximum_iterations,
    figure=setting.figure,
)
figures.show(fig, f"{setting.stem}_cap{written_maximum_iterations}", summary, per_seed)
measures.run_summary(capped)

# %% [markdown]
# ## Rerun recordings: greedy rollouts of the trained tables; the learning curves apart

# %%
recorded = [s for s in specs if s.seed in seeds[:recorded_count]]
with recording.Recording(paths.recordings() / "02_qlearning.rrd") as rec:
    greedy = recording.greedy_rollouts(rec, recorded)
with recording.Recording(paths.recordings() / "02_qlearning_learning_curves.rrd") as rec:
    rec.learning_curves(table)
recording.greedy_summary(greedy)

# %% [markdown]
# ## A video of the greedy policy: the first α, the first seed (MuJoCo's renderer)

# %%
video.greedy_video(next(s for s in specs if s.seed == seeds[0]))
