"""The balance-robot domain, as a dm_control suite domain reads: :func:`load` a scenario,
``reset``, ``step``.

This module is the public face of :mod:`replication.world`: the task and its environment
(:mod:`replication.world.task`), the physics of named accessors
(:mod:`replication.world.physics`), the scenarios (:mod:`replication.world.scenarios`)
and the loops every iteration runs in (:mod:`replication.world.loops`)::

    >>> from replication import env
    >>> e = env.load("gazebo", seed=0)      # the authors' world
    >>> ts = e.reset(); ts = e.step([0.5])   # dm_env contract; or e.advance(0.5)
"""

from replication.world.loops import RAD2DEG
from replication.world.physics import Physics, make_physics, quat_y_reading
from replication.world.scenarios import QUAT_Y_SCALE, Scenario, ScenarioError, get, names
from replication.world.task import (
    ACTION_ALLOWED,
    ACTION_NAME,
    MAX_COMMAND,
    PAPER_ACTIONS,
    Balance,
    BalanceEnvironment,
    load,
    true_pitch_limit,
    wheel_command,
)

__all__ = [
    "ACTION_ALLOWED",
    "ACTION_NAME",
    "MAX_COMMAND",
    "PAPER_ACTIONS",
    "QUAT_Y_SCALE",
    "RAD2DEG",
    "Balance",
    "BalanceEnvironment",
    "Physics",
    "Scenario",
    "ScenarioError",
    "get",
    "load",
    "make_physics",
    "names",
    "quat_y_reading",
    "true_pitch_limit",
    "wheel_command",
]
