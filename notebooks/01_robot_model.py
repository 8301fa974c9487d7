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
# # 01 · The robot model (Figs. 1, 2, 3)
#
# Fig. 1, the block diagram of the model, and Fig. 3, the controller's feedback loop, are
# drawn from the numbers the simulation uses (`replication.world.model`, the scenario). Fig. 2 is
# an offscreen MuJoCo render of the robot in place of the paper's Gazebo picture.
# Nothing here trains; `seeds` picks the initial tilt of the rendered pose, and
# `episodes` is accepted (and checked) only so every notebook takes the same parameters.

# %% tags=["parameters"]
scenario: str = "gazebo"  # registered scenario: gazebo (the authors' world), paper, original-code, learnable, upright-com
seeds: list = [0, 1, 2, 3, 4]  # the first seed draws the rendered initial tilt
episodes: int = 1500  # unused here; the pipeline passes the same parameters to every notebook
iterations: int = 2000  # iteration cap (scenario override max_iterations)
render_width: int = 640  # Fig. 2 render width, pixels
render_height: int = 480  # Fig. 2 render height, pixels

# %%
from replication import parameters
from replication.outputs import figures
from replication.world import scenarios

globals().update(parameters.check(globals()))  # the declared parameters, checked; list texts parsed
sc = scenarios.get(scenario, max_iterations=iterations)
sc

# %% [markdown]
# ## Fig. 1 — Simple block diagram of the model

# %%
fig, blocks = figures.model_block_diagram(sc)
figures.show(fig, "fig1_model_block_diagram", blocks)

# %% [markdown]
# ## Fig. 2 — The model (MuJoCo render, in place of the Gazebo model)

# %%
fig, geoms, images = figures.robot_render(
    scenario, seed=seeds[0], height=render_height, width=render_width, cameras=("free", "side")
)
figures.show(fig, "fig2_mujoco_model", geoms)
geoms

# %% [markdown]
# ## Fig. 3 — Controller block diagram

# %%
fig, blocks = figures.controller_block_diagram(sc)
figures.show(fig, "fig3_controller_block_diagram", blocks)
