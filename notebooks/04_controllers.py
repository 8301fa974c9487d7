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
# # 04 · Classical controllers and the trained DQN (Fig. 8)
#
# The PID, fuzzy-P and LQR controllers of the authors' earlier paper with their published
# gains and laws (`replication.controllers`), beside an LQR designed on the MuJoCo model
# itself and the greedy policy of the DQN of run 2 (2 × 40, γ 0.9, α 0.7). One episode per
# controller and seed; the seed draws the initial tilt. The DQN runs come from the sweep
# cache (trained here if missing). In `gazebo` the controllers run as the authors' nodes
# did, one command per IMU message (one physics step) with physics never paused
# (`experiments.CONTROLLER_OVERRIDES`); the DQN runs as it was trained.
#
# Writes, per scenario rolled out, `data/04_rollouts_<scenario>.parquet` (the stacked
# rollouts, with the settings they were made with): for `scenario`, for `compare_scenario`
# (controllers only) and for each of `report_scenarios`, which the report (07) reads.

# %% tags=["parameters"]
scenario: str = "gazebo"  # registered scenario: gazebo (the authors' world), paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # one rollout per controller and seed (and one DQN run per seed)
episodes: int = 1500  # training episodes of the DQN shown beside the controllers (paper: 1500)
iterations: int = 2000  # iteration cap per episode -> scenario max_iterations (paper: 2000)
include_dqn: bool = True  # roll out the trained DQN greedy policy too
recorded_count: int = 2  # seeds whose rollouts go into the Rerun recording
camera_every: int = 250  # a camera frame every this many iterations in the recording (0: none)
compare_scenario: str = "upright-com"  # the controllers again where upright is an equilibrium
report_scenarios: list = ["paper", "original-code", "learnable"]  # rolled out for the report (07)

# %%
from replication import env, files, parameters, paths
from replication.outputs import figures, recording
from replication.paper import experiments, settings

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
stem = settings.FIG8_DQN.stem

# %% [markdown]
# ## Compute: the DQN runs (cached), then the rollouts, recorded

# %%
with recording.Recording(
    paths.recordings() / "04_controllers.rrd", camera_every=camera_every
) as rec:
    rollouts = experiments.run_fig8(
        scenario,
        seeds,
        episodes,
        iterations,
        include_dqn=include_dqn,
        recording=rec,
        record_seeds=seeds[:recorded_count],
    )
summary = experiments.rollout_summary(rollouts)
files.write_table(summary, paths.data() / "04_controllers_summary.csv")
summary

# %% [markdown]
# ## Fig. 8 — Performance curves (pitch vs time), and the first 0.5 s, where the controllers differ most

# %%
limit = env.true_pitch_limit(scenario)
fig, data = figures.pitch_response(rollouts, limit=limit, paper_caption=settings.FIG8_DQN.caption)
figures.show(fig, stem, summary, data, scenario=scenario)
fig, data = figures.pitch_response(rollouts, limit=limit, max_time=0.5)
figures.show(fig, stem + "_first_half_second", None, data)

# %% [markdown]
# ## Beyond the paper: the same controllers in `compare_scenario`
#
# With the URDF's centre of mass 44 mm ahead of the axle, upright is not an equilibrium:
# staying inside the limit means accelerating forward. In `upright-com` the centre of
# mass is over the axle, and the model-based LQR is the textbook answer.

# %%
compared = experiments.run_fig8(compare_scenario, seeds, episodes, iterations, include_dqn=False)
compared_summary = experiments.rollout_summary(compared)
fig, data = figures.pitch_response(compared, limit=env.true_pitch_limit(compare_scenario))
figures.show(fig, f"{stem}_{compare_scenario}", compared_summary, data, scenario=compare_scenario)
compared_summary

# %% [markdown]
# ## For the report: the rollouts of every scenario it measures (only those not written yet)

# %%
for_report = {
    sc: experiments.fig8_rollouts(sc, seeds, episodes, iterations) for sc in report_scenarios
}
{sc: f"{len(t)} rows in data/{experiments.rollouts_path(sc).name}" for sc, t in for_report.items()}
