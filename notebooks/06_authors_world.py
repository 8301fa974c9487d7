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
# # 06 · The match to the authors' own output
#
# The authors' DQN notebook printed two records of the world it ran in
# (`replication.authors`): the replay memory after a 1000-step random pre-fill that, by a
# scaling bug, never reset, and the training log of its 2 × 40 DQN. Their fingerprints —
# whole-step quanta, direction changes only at the plugin's 10 Hz updates, a bounded random
# walk, zero-reward episodes after failures, when the DQN first and then always reached
# 2000 — are measured here on the authors' data and on every scenario variant: a simulated
# pre-fill per seed (`evidence.simulate_prefill`) and the variant's runs of the same DQN
# (notebook 05's, from the run store). The rule (`paper.match.match_verdict`): a variant
# *matches* a fingerprint if the authors' value lies within its per-seed range, widened by
# 15 % of the authors' value.

# %% tags=["parameters"]
scenario: str = "gazebo"  # the headline scenario (its pre-fill is drawn beside the authors')
seeds: list = [0, 1, 2, 3, 4]  # one simulated pre-fill and one DQN run per seed and variant
episodes: int = 1500  # training episodes of the DQN runs (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
compared_scenarios: list = []  # registered scenarios to match (empty: all of them)
ablation_bases: list = ["gazebo"]  # and each mechanism of these undone in turn
drawn_episodes: int = 120  # first episodes drawn of each training log

# %%
import pandas as pd

from replication import authors, evidence, files, parameters, paths
from replication.outputs import figures
from replication.paper import experiments, match

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
authors.SOURCE

# %% [markdown]
# ## The authors' fingerprints

# %%
pd.Series(evidence.authors_fingerprints(), name="authors")

# %% [markdown]
# ## Compute: each variant's pre-fills and DQN logs (the runs are notebook 05's, stored)

# %%
values = match.run_match(compared_scenarios, ablation_bases, seeds, episodes, iterations)
table = match.match_table(values)
files.write_table(table, paths.data() / "06_match.csv")
match.match_counts(table)

# %% [markdown]
# ## The match, fingerprint by fingerprint

# %%
table.pivot_table(
    index="fingerprint", columns="variant", values="verdict", aggfunc="first", sort=False
)

# %% [markdown]
# ## The pre-fill: the authors' walk beside the headline scenario's and a free robot's

# %%
traces = {"authors (cell 23)": evidence.authors_prefill_qy()}
simulated = {f"{sc}, seed {seeds[0]}": sc for sc in dict.fromkeys([scenario, "paper"])}
for label, sc in simulated.items():
    traces[label] = evidence.simulate_prefill(sc, seeds[0])
fig, data = figures.prefill_traces(
    traces, evidence.authors_fingerprints()["quantum"], scenarios=simulated
)
figures.show(fig, "fig_authors_prefill", data)

# %% [markdown]
# ## The DQN log: the authors' first episodes beside each seed's in the headline scenario

# %%
logs = {"authors (cell 28)": authors.episode_log()["length"].to_numpy()}
log_learner = {experiments.LOG_LEARNER: experiments.SCENARIO_LEARNERS[experiments.LOG_LEARNER]}
headline = experiments.run_scenarios([scenario], seeds, episodes, iterations, (), log_learner)
for seed, lengths in match.log_lengths(headline).items():
    logs[f"{scenario}, seed {seed}"] = lengths
caps = {label: iterations for label in logs} | {"authors (cell 28)": authors.NOTEBOOK_ITERATIONS}
simulated = {label: scenario for label in logs if label != "authors (cell 28)"}
fig, data = figures.episode_logs(logs, episodes=drawn_episodes, cap=caps, scenarios=simulated)
figures.show(fig, "fig_authors_log", data)
