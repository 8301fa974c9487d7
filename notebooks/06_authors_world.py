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
# # 06 · The authors' output as evidence that can fail
#
# The authors' notebook printed two records of the world it ran in
# (`replication.authors`): the replay memory after a 1000-step random pre-fill that, by a
# scaling bug, never reset, and the training log of its 2 × 40 DQN. Their fingerprints
# (`replication.paper.match.FINGERPRINTS`) are measured here on the authors' data and on
# every scenario variant over many seeds: a simulated pre-fill per seed, and the first
# episodes of both DQN recipes per seed (the notebook's 2 × 40 and Fig. 6's 2 × 20; the
# full 1500 episodes of the 2 × 40 in the headline scenario). The rule
# (`paper.match.match_verdict`): a variant *matches* a fingerprint if the authors' value
# lies within the central 95 % of its per-seed values. Fingerprints a scenario was fitted
# to are *in-sample* and left out of the headline; a fingerprint some other registered
# scenario fails is *discriminating*. The log is also judged as a whole: the share of seeds
# whose log is like the authors' on every early fingerprint at once.

# %% tags=["parameters"]
scenario: str = "gazebo"  # the headline scenario (its pre-fill is drawn beside the authors')
seeds: list = [0, 1, 2, 3, 4]  # the seeds drawn in the figures
episodes: int = 1500  # training episodes of the full-length runs (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
compared_scenarios: list = []  # registered scenarios to match (empty: all of them)
ablation_bases: list = ["gazebo"]  # and each mechanism of these undone in turn
draw_seed_count: int = 30  # seeds 0..n-1 of every pre-fill and early log (at least 30)
draw_episodes: int = 200  # episodes of the early logs (the early-log fingerprints need 200)
full_seed_count: int = 30  # seeds of the full-length 2x40 runs in the headline scenario
drawn_episodes: int = 120  # first episodes drawn of each training log

# %%
import json

import pandas as pd

from replication import authors, evidence, files, parameters, paths
from replication.outputs import figures
from replication.paper import draws, experiments, match

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
draw_seeds, full_seeds = list(range(draw_seed_count)), list(range(full_seed_count))
early = min(draw_episodes, episodes)
variants = experiments.scenario_variants(compared_scenarios, ablation_bases)
latency = draws.latency_variants(scenario)
authors.SOURCE

# %% [markdown]
# ## The authors' fingerprints

# %%
pd.Series(evidence.authors_fingerprints(), name="authors")

# %% [markdown]
# ## Compute: pre-fills and early logs of every variant; the full logs of the headline one

# %%
prefill = pd.concat(
    [match.prefill_values(v, sc, over, draw_seeds) for v, (sc, over) in variants.items()],
    ignore_index=True,
)
early_runs = draws.run_draws(variants, draw_seeds, early, iterations)
latency_runs = draws.run_draws(
    latency, draw_seeds, early, iterations, {"2x40": draws.RECIPES["2x40"]}
)
full_runs = draws.run_draws(
    {scenario: variants[scenario]},
    full_seeds,
    episodes,
    iterations,
    {"2x40": draws.RECIPES["2x40"]},
)
logs = draws.log_values(early_runs, iterations)
full_logs = draws.log_values(full_runs, iterations)
logs = pd.concat(
    [logs[~((logs["variant"] == scenario) & (logs["recipe"] == "2x40"))], full_logs],
    ignore_index=True,
)
files.write_table(prefill, paths.data() / "06_prefill_values.parquet")
files.write_table(logs, paths.data() / "06_log_values.parquet")

# %% [markdown]
# ## The match, fingerprint by fingerprint

# %%
table = match.match_table(prefill, logs, variants)
files.write_table(table, paths.data() / "06_match.csv")
headline = match.headline(table, scenario)
files.write_text(paths.data() / "06_match_headline.json", json.dumps(headline, indent=1))
table[table["variant"] == scenario][
    [
        "fingerprint",
        "recipe",
        "sample",
        "authors",
        "median",
        "lo",
        "hi",
        "percentile",
        "verdict",
        "failed_by",
    ]
]

# %%
match.match_counts(table)

# %% [markdown]
# ## The log as a whole: how often a seed's log is like the authors'

# %%
latency_logs = draws.log_values(latency_runs, iterations)  # its `gazebo` is already in logs
joint = match.joint_log_match(
    pd.concat([logs, latency_logs[~latency_logs["variant"].isin(logs["variant"])]])
)
files.write_table(joint, paths.data() / "06_joint_log.csv")
joint

# %% [markdown]
# ## The claims on the DQN as draws: how often one run does what the paper says

# %%
rates = pd.concat(
    [
        draws.draw_rates(early_runs, iterations=iterations),
        draws.draw_rates(full_runs, iterations=iterations),
    ],
    ignore_index=True,
)
files.write_table(rates, paths.data() / "06_draw_rates.csv")
rates[rates["variant"] == scenario]

# %% [markdown]
# ## The network's latency: iterations whose action the network computed, longer

# %%
latency_logs = draws.log_values(latency_runs, iterations).assign(scenario=scenario)
what = {k: match.FINGERPRINTS[k].what for k in match.EARLY_LOG}
fig, data = figures.log_fingerprints_by_variant(
    latency_logs, evidence.authors_fingerprints(), match.EARLY_LOG, what
)
figures.show(fig, f"fig_authors_latency_{scenario}", data)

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
# ## The DQN log: the authors' first episodes beside seeds of the headline scenario

# %%
logs_drawn = {"authors (cell 28)": authors.episode_log()["length"].to_numpy()}
for seed, lengths in match.log_lengths(full_runs[full_runs["seed"].isin(seeds)]).items():
    logs_drawn[f"{scenario}, seed {seed}"] = lengths
caps = {label: iterations for label in logs_drawn} | {
    "authors (cell 28)": authors.NOTEBOOK_ITERATIONS
}
simulated = {label: scenario for label in logs_drawn if label != "authors (cell 28)"}
fig, data = figures.episode_logs(logs_drawn, episodes=drawn_episodes, cap=caps, scenarios=simulated)
figures.show(fig, "fig_authors_log", data)
