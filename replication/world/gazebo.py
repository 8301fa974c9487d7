"""The authors' Gazebo world between two readings, one physics step at a time.

The authors' robot ran in Gazebo classic (ODE, 1 ms steps) under two drive plugins and a
Python training loop talking to it over ROS services. What happened between two of the
loop's readings differs from a free inverted pendulum in four ways, each a field of
:class:`~replication.world.scenarios.Scenario` and each traced to a source line there:

* **velocity reset** (``velocity_reset``): ``gazebo_ros_planar_move`` sets every link's
  linear and angular velocity to its (zero) command before every physics step, so each
  step starts from rest and momentum never builds;
* **the diff-drive plugin's clock** (``command_hold``, ``targets_survive_reset``): the
  wheel targets follow the newest command only at the plugin's 10 Hz updates, checked at
  the start of every physics step; its ``Reset()`` clears the stored command but not the
  joints' velocity targets, which act until the first update after the reset;
* **the loop's timing** (``steps_per_iteration``, ``network_steps_per_iteration``,
  ``publish_after_steps``): each iteration of the loop let a random number of physics
  steps run (the latency of its ``unpause``/``pause`` service calls), in the proportions
  counted from the authors' pre-fill trace; an iteration whose action the network
  computed can last another number (``model.predict`` runs with physics running, cell
  28); and the training loop publishes its command after the steps, right before the
  reading, where the pre-fill loop publishes first (cells 28 and 22);
* **paused and running resets** (``stale_first_reading``, ``reset_wait``): every training
  episode ended with physics paused, so the next reset, the 1 s wait and the first
  reading happened with no physics step and no new IMU message: the first reading is the
  previous episode's last one, and the first iteration's reading, taken right after
  ``unpause``, is still it with the probability measured from the log. A reset with
  physics running (the first of a session, and the one after the pre-fill, which ends
  unpaused) waits ``reset_wait`` with the previous targets acting and reads afresh.

The per-step mechanics (the update check, the velocity reset, the drawn steps, the stale
reading) are loops of :mod:`replication.world.loops`, on the environment's
:class:`~replication.world.state.WorldState`; :class:`GazeboWorld` is what happens at a
reset, and the draws. Its random numbers (steps per iteration, stale readings) come from
the task's ``random``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from replication.world import loops

if TYPE_CHECKING:  # pragma: no cover
    from replication.world.state import WorldState

#: Iteration lengths are drawn this many at a time (refilled at each reset).
CHUNK = 256


class GazeboWorld:
    """The reset and the draws of one environment's Gazebo world (module docstring).

    Args:
        scenario: its ``velocity_reset``, ``command_hold``, ``targets_survive_reset``,
            ``steps_per_iteration``, ``stale_first_reading``, ``reset_wait`` and
            ``physics_dt`` are read.
        state: the environment's state, whose Gazebo fields this world sets.
    """

    def __init__(self, scenario, state: WorldState):
        dt = scenario.physics_dt
        self.state = state
        w = state.world
        w.stepwise = 1
        w.velocity_reset = bool(scenario.velocity_reset)
        w.hold_steps = int(round(scenario.command_hold / dt))
        self.cdfs = [_cdf(scenario.steps_per_iteration), _cdf(scenario.network_steps_per_iteration)]
        w.drawn = self.drawn = self.cdfs[0] is not None
        w.gdrawn = self.network_drawn = self.cdfs[1] is not None
        w.publish_after = bool(scenario.publish_after_steps)
        self.survive = bool(scenario.targets_survive_reset)
        self.stale_p = scenario.stale_first_reading
        w.stale_on = self.stale_p is not None
        self.wait_steps = int(round(scenario.reset_wait / dt))
        self._targets = np.zeros(2)
        self._random: np.random.RandomState | None = None

    def forget(self) -> None:
        """A new simulation session: no previous episode, no surviving targets (what a
        freshly launched Gazebo gives; :meth:`BalanceEnvironment.reseed` calls it)."""
        w = self.state.world
        w.stepped = w.paused = 0
        w.previous = math.nan
        self.state.data.ctrl[:] = 0.0

    def before_reset(self) -> None:
        """Called before the state is reset: keeps what the reset does not erase."""
        if self.state.world.stepped:
            self.state.world.previous = self.state.fresh_reading()
        self._targets[:] = self.state.data.ctrl[:2]

    def after_reset(self, random: np.random.RandomState) -> None:
        """Called once the robot is placed: the plugin's ``Reset()``, then for a paused
        reset the stale draw, for a running one the wait."""
        self._random = random
        w = self.state.world
        w.steps = 0
        w.latest = 0.0  # Reset(): x_ = 0
        if self.survive:  # Reset() leaves the joints' velocity targets as they were
            self.state.data.ctrl[:2] = self._targets
            w.next_update = w.hold_steps + 1  # the first update when t - 0 > period
        else:
            w.next_update = 0
        w.wk = w.wn = w.gk = w.gn = 0
        paused = bool(w.paused) and self.stale_p is not None
        w.paused_reset, w.stale = paused, 0
        if self.stale_p is not None:
            u = random.random_sample()  # drawn every reset, so the stream does not branch
            w.stale = paused and u < self.stale_p
        if self.wait_steps and not paused:
            loops.physics_steps(self.state.record, self.state.physics, self.wait_steps)

    def refill(self, row: int) -> None:
        """The next :data:`CHUNK` iteration lengths of a row (0: every iteration, 1: a
        network's), drawn from the task's ``random``."""
        u = self._random.random_sample(CHUNK)
        self.state.draws[row] = np.searchsorted(self.cdfs[row], u, side="right")
        w = self.state.world
        if row:
            w.gk, w.gn = 0, CHUNK
        else:
            w.wk, w.wn = 0, CHUNK


def _cdf(shares) -> np.ndarray | None:
    """The cumulative shares of a steps-per-iteration histogram (None: not drawn)."""
    probs = np.asarray(shares, dtype=float)
    return np.cumsum(probs) if probs.size else None
