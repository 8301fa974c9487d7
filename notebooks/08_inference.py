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
# # 08 · The world's unknowns, inferred
#
# The `gazebo` world fixes five things the authors' code leaves open: the wheel torque
# limit, the diff-drive's command hold, the loop's steps per iteration (here a latency
# model: a Gamma latency of mean *m* and coefficient of variation *c* per iteration), the
# chance that a paused reset's first reading is stale, and the initial tilt. ABC-SMC
# (pyabc) infers them from the authors' printed output (`replication.paper.inference`):
# a simulator runs the notebook's pre-fill and a random-policy training log in one session
# of the world, and the particles whose **in-sample** statistics come close to the
# authors' survive. The **held-out** statistics are never fitted: the posterior predicts
# them, and the authors' percentile among the predictions is the check. So is the
# torque: its interval should contain the diff-drive plugin's 5 N·m default, which
# nothing was fitted to.

# %% tags=["parameters"]
scenario: str = "gazebo"  # the world whose unknowns are inferred (its other fields are kept)
seeds: list = [0, 1, 2, 3, 4]  # the first seeds the inference and its simulations
episodes: int = 1500  # the pipeline's episodes: at the paper's 1500 the full budget, below it QUICK
iterations: int = 2000  # the pipeline's cap (unused: the simulated log keeps the authors' 2000)
population: int = 0  # particles per ABC-SMC generation (0: the budget's)
generations: int = 0  # ABC-SMC generations (0: the budget's)
draws: int = 0  # posterior draws simulated for the predictive (0: the budget's)

# %%
import pandas as pd

from replication import files, parameters, paths
from replication.outputs import figures
from replication.paper import inference, posterior

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
plan = inference.budget(episodes, population, generations, draws)
plan

# %% [markdown]
# ## The unknowns, their priors, and the statistics

# %%
pd.DataFrame([u.__dict__ for u in inference.UNKNOWNS]).drop(columns="domain")

# %%
authors = inference.observed()
pd.DataFrame(
    [
        {"statistic": s, "kind": kind, "what": what, "authors": authors[s]}
        for kind, table in (("in-sample", inference.IN_SAMPLE), ("held-out", inference.HELD_OUT))
        for s, what in table.items()
    ]
)

# %% [markdown]
# ## Compute: ABC-SMC on the in-sample statistics

# %%
post = inference.run(
    plan.population, plan.generations, seed=seeds[0], base=scenario, failures=plan.failures
)
files.write_table(post.particles, paths.data() / "08_posterior.parquet")
files.write_table(post.generations, paths.data() / "08_abc_generations.csv")
post.generations

# %% [markdown]
# ## The posterior: medians and 95 % credible intervals; the torque check

# %%
summary = posterior.summary(post)
files.write_table(summary, paths.data() / "08_posterior_summary.csv")
summary

# %% [markdown]
# ## The posterior predictive: the authors' percentile among simulated draws

# %%
predictive, values = posterior.predictive(post, plan.draws, seed=seeds[0], failures=plan.failures)
files.write_table(predictive, paths.data() / "08_predictive.csv")
predictive

# %% [markdown]
# ## Figures

# %%
units = {u.name: u.unit for u in inference.UNKNOWNS}
fig, data = figures.posterior_pairs(
    post.particles, post.priors, units, inference.registered(scenario), posterior.CHECKS, scenario
)
figures.show(fig, "fig_posterior", data)

# %%
fig, data = figures.predictive_panels(values, predictive, scenario)
figures.show(fig, "fig_posterior_predictive", data)
