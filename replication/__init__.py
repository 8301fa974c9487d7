"""Replication of Rahman, Rashid & Hossain (2018), arXiv 1807.08272, in MuJoCo/dm_control.

The simulation: :mod:`replication.world.model` (the MJCF), :mod:`replication.world.scenarios` (every
paper-vs-code choice), :mod:`replication.env` (the dm_control task), :mod:`~replication.agents`
and :mod:`~replication.train` (the learners and their loop), :mod:`replication.world.gym_env` (a
Gymnasium adapter, ``replication/BalanceRobot-v0``, episodes capped at the default
scenario's 2000 iterations). Above it, one job per folder:
``runs/`` (keyed, stored, swept runs), ``analysis/`` (statistics and measures),
``paper/`` (the paper's settings, experiments, claims and discrepancies) and ``outputs/``
(provenance and the report); the README draws the layers.
"""

import os

from replication.world.scenarios import get as _scenario

# Headless by default: MuJoCo renders offscreen through EGL (no display needed).
os.environ.setdefault("MUJOCO_GL", "egl")

GYM_ID = "replication/BalanceRobot-v0"
#: The adapter's default scenario (``BalanceRobotEnv(scenario=...)``): its iteration cap
#: is the registration's ``max_episode_steps``.
GYM_SCENARIO = "learnable"


def _register_gym() -> None:
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is in the lock
        return
    if GYM_ID not in gymnasium.registry:
        gymnasium.register(
            id=GYM_ID,
            entry_point="replication.world.gym_env:BalanceRobotEnv",
            max_episode_steps=_scenario(GYM_SCENARIO).max_iterations,
        )


_register_gym()
