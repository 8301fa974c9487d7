"""The authors' Gazebo world between two readings, one physics step at a time.

The authors' robot ran in Gazebo classic (ODE, 1 ms steps) under two drive plugins and a
Python training loop talking to it over ROS services. What happened between two of the
loop's readings differs from a free inverted pendulum in four ways, each a field of
:class:`~replication.scenarios.Scenario` and each traced to a source line there:

* **velocity reset** (``velocity_reset``): ``gazebo_ros_planar_move`` sets every link's
  linear and angular velocity to its (zero) command before every physics step, so each
  step starts from rest and momentum never builds;
* **the diff-drive plugin's clock** (``command_hold``, ``targets_survive_reset``): the
  wheel targets follow the newest command only at the plugin's 10 Hz updates, checked at
  the start of every physics step; its ``Reset()`` clears the stored command but not the
  joints' velocity targets, which act until the first update after the reset;
* **the loop's timing** (``steps_per_iteration``): each iteration of the loop let a
  random number of physics steps run (the latency of its ``unpause``/``pause`` service
  calls), in the proportions counted from the authors' pre-fill trace;
* **a paused reset** (``stale_first_reading``, ``reset_wait``): every episode ended with
  physics paused, so the reset, the 1 s wait and the first reading happened with no
  physics step and no new IMU message: the first reading is the previous episode's last
  one, and the first iteration's reading, taken right after ``unpause``, is still it
  with the probability measured from the log.

:class:`GazeboWorld` holds this state for one environment; both stepping paths of
:class:`replication.env.BalanceEnvironment` (its fast ``advance`` and dm_control's own
``Environment.step``) call the same methods in the same order, so they stay bit-identical.
Its random numbers (steps per iteration, stale readings) come from the task's ``random``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from replication import model

#: Random numbers are drawn this many at a time (refilled at each reset).
CHUNK = 256


class GazeboWorld:
    """Per-step mechanics of one environment (see the module docstring).

    Args:
        scenario: the scenario (its ``velocity_reset``, ``command_hold``,
            ``targets_survive_reset``, ``steps_per_iteration``, ``control_period``,
            ``stale_first_reading``, ``reset_wait`` and ``physics_dt``).
        model_ptr, data_ptr: the MuJoCo model and data it steps.
        read: a function returning the current (fresh) pitch reading.
    """

    def __init__(self, scenario, model_ptr, data_ptr, read):
        dt = scenario.physics_dt
        self.m, self.d, self.read = model_ptr, data_ptr, read
        self.velocity_reset = bool(scenario.velocity_reset)
        self.hold_steps = int(round(scenario.command_hold / dt))
        self.survive = bool(scenario.targets_survive_reset)
        probs = np.asarray(scenario.steps_per_iteration, dtype=float)
        self.cdf = np.cumsum(probs) if probs.size else None
        self.fixed_steps = int(scenario.control_period)
        self.stale_p = scenario.stale_first_reading
        self.wait_steps = int(round(scenario.reset_wait / dt))
        self.radius = model.WHEEL_RADIUS
        # State: the newest command, the physics steps since the reset and the next update.
        self.latest = 0.0
        self.steps = 0
        self.next_update = 0
        self.iteration = 0
        self.stepped = False  # any physics step since construction (a previous episode)
        self.previous = math.nan  # the previous episode's last reading
        self.stale = False  # this episode's first iteration reads the stale message
        self._targets = np.zeros(2)
        self._ctrl = data_ptr.ctrl  # live views, fetched once (each access makes a view)
        self._zero = data_ptr.qvel.fill if self.velocity_reset else None
        self._draws: list[int] = []
        self._k = 0
        self._random = None

    # --- reset --------------------------------------------------------------------------
    def forget(self) -> None:
        """A new simulation session: no previous episode, no surviving targets (what a
        freshly launched Gazebo gives; :meth:`BalanceEnvironment.reseed` calls it)."""
        self.stepped = False
        self.previous = math.nan
        self.d.ctrl[:] = 0.0

    def before_reset(self) -> None:
        """Called before the state is reset: keeps what the reset does not erase."""
        if self.stepped:
            self.previous = self.read()
        self._targets[:] = self.d.ctrl[:2]

    def after_reset(self, random: np.random.RandomState) -> None:
        """Called once the robot is placed: the plugin's ``Reset()`` and the wait."""
        self._random = random
        self.iteration = 0
        self.steps = 0
        self.latest = 0.0  # Reset(): x_ = 0
        if self.survive:  # Reset() leaves the joints' velocity targets as they were
            self.d.ctrl[:2] = self._targets
            self.next_update = self.hold_steps + 1  # first update when t - 0 > period
        else:
            self.next_update = 0
        self._draws = []
        self._k = 0
        self.stale = False
        if self.stale_p is not None:
            u = random.random_sample()  # drawn every reset, so the stream does not branch
            self.stale = self.stepped and u < self.stale_p
        if self.wait_steps:
            self.run(self.wait_steps)

    def first_reading(self) -> float:
        """The episode's first reading: the previous episode's last under a paused reset."""
        if self.stale_p is not None and self.stepped:
            return self.previous
        return self.read()

    # --- one iteration ------------------------------------------------------------------
    def command(self, v: float) -> None:
        """The loop publishes ``v`` (m/s, already clipped); without a hold it acts at once."""
        self.latest = v
        if not self.hold_steps:
            self._ctrl[0] = self._ctrl[1] = v / self.radius

    def _refill(self) -> None:
        """The next :data:`CHUNK` iteration lengths, drawn from the task's ``random``."""
        u = self._random.random_sample(CHUNK)
        self._draws = np.searchsorted(self.cdf, u, side="right").tolist()
        self._k = 0

    def run(self, n: int) -> None:
        """``n`` physics steps: the plugin's update check, the velocity reset, ``mj_step``."""
        m, d, step, zero = self.m, self.d, mujoco.mj_step, self._zero
        ctrl, hold, k, nxt = self._ctrl, self.hold_steps, self.steps, self.next_update
        for _ in range(n):
            if hold and k >= nxt:  # UpdateChild at WorldUpdateBegin
                ctrl[0] = ctrl[1] = self.latest / self.radius
                nxt += hold
            if zero is not None:
                zero(0.0)
            step(m, d)
            k += 1
        self.steps, self.next_update = k, nxt
        if n:
            self.stepped = True

    def iterate(self) -> None:
        """One iteration's physics (the command was given with :meth:`command`)."""
        if self.cdf is None:
            self.run(self.fixed_steps)
        else:
            if self._k == len(self._draws):
                self._refill()
            self.run(self._draws[self._k])
            self._k += 1
        self.iteration += 1

    def reading(self) -> float:
        """The reading the loop gets after the current iteration."""
        if self.iteration == 0:
            return self.first_reading()
        if self.iteration == 1 and self.stale:
            return self.previous
        return self.read()
