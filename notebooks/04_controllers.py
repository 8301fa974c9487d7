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
# # 04 · Classical controllers and the trained DQN (Fig. 8)
#
# The PID, fuzzy-P and LQR controllers of the authors' earlier paper with their published
# gains and laws (`replication.controllers`), beside an LQR designed on the MuJoCo model
# itself and the greedy policy of the DQN of run 2 (2 × 40, γ 0.9, α 0.7). One episode per
# controller and seed; the seed draws the initial tilt. The DQN runs come from the sweep
# cache (trained here if missing).

# %% tags=["parameters"]
scenario: str = "learnable"  # registered scenario: paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # one rollout per controller and seed (and one DQN run per seed)
episodes: int = 1500  # training episodes of the DQN shown beside the controllers (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
include_dqn: bool = True  # roll out the trained DQN greedy policy too
recorded_count: int = 2  # seeds whose rollouts go into the Rerun recording
camera_every: int = 250  # a camera frame every this many iterations in the recording (0: none)
compare_scenario: str = "upright-com"  # the controllers again where upright is an equilibrium

# %%
from IPython.display import Image, display

from replication import experiments, figures, paths, recording, sweep

sweep.check_parameters(
    scenario=scenario,
    seeds=seeds,
    episodes=episodes,
    iterations=iterations,
    include_dqn=include_dqn,
    recorded_count=recorded_count,
    camera_every=camera_every,
    compare_scenario=compare_scenario,
)

# %% [markdown]
# ## Compute: the DQN runs (cached), then the rollouts, recorded

# %%
dqn_specs = experiments.fig8_dqn_specs(scenario, seeds, episodes, iterations) if include_dqn else []
dqn_table = sweep.run_sweep(dqn_specs) if include_dqn else None
learned = experiments.trained_policies(dqn_specs) if include_dqn else None
with recording.Recording(
    paths.recordings() / "04_controllers.rrd", camera_every=camera_every
) as rec:
    rollouts = experiments.controller_rollouts(
        scenario,
        seeds,
        iterations,
        learned=learned,
        recording=rec,
        record_seeds=seeds[:recorded_count],
    )
rollouts.to_parquet(paths.data() / "04_controllers_rollouts.parquet", index=False)
summary = experiments.rollout_summary(rollouts)
summary.to_csv(paths.data() / "04_controllers_summary.csv", index=False)
summary

# %% [markdown]
# ## Fig. 8 — Performance curves (pitch vs time)

# %%
fig, data = figures.pitch_response(rollouts, limit=experiments.true_pitch_limit(scenario))
fig8 = figures.save(fig, "fig8_controllers", summary, data)
display(Image(filename=fig8["png"]))

# %% [markdown]
# The first 0.5 s, where the controllers differ most.

# %%
fig, data = figures.pitch_response(
    rollouts, limit=experiments.true_pitch_limit(scenario), max_time=0.5
)
fig8_zoom = figures.save(fig, "fig8_controllers_first_half_second", None, data)
display(Image(filename=fig8_zoom["png"]))

# %% [markdown]
# ## Beyond the paper: the same controllers in `compare_scenario`
#
# With the URDF's centre of mass 44 mm ahead of the axle, upright is not an equilibrium:
# staying inside the limit means accelerating forward. In `upright-com` the centre of
# mass is over the axle, and the model-based LQR is the textbook answer.

# %%
compared = experiments.controller_rollouts(compare_scenario, seeds, iterations)
compared.to_parquet(paths.data() / "04_controllers_rollouts_compare.parquet", index=False)
compared_summary = experiments.rollout_summary(compared)
fig, data = figures.pitch_response(compared, limit=experiments.true_pitch_limit(compare_scenario))
fig8_compare = figures.save(fig, "fig8_controllers_" + compare_scenario, compared_summary, data)
display(Image(filename=fig8_compare["png"]))
compared_summary
