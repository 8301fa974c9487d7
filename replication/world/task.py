"""The balance task and its environment: a dm_control task of the paper's two-wheeled
robot, and the suite-style :func:`load`.

The task (paper, Section III and Algorithm 1): keep the pitch reading inside
``scenario.pitch_limit``. Reward 1 for every iteration that ends inside the limit; the
iteration that leaves it ends the episode with reward 0 and discount 0. The -100 penalty
of Algorithm 1 is the agents' business (their update rule), not the environment's. The
episode is truncated (discount 1) after ``max_iterations``.

The action is the diff-drive command ``v`` in m/s (``cmd_vel.linear.x``); both wheels are
velocity-servoed to ``v / wheel radius`` with the scenario's torque limit. With a
non-zero ``command_hold`` the servo targets change only every ``command_hold`` seconds of
simulated time, as the Gazebo plugin's 10 Hz update did.

Every iteration, on either path, is one call of the loops (:mod:`replication.world.loops`)
on the environment's :class:`~replication.world.state.WorldState`: ``fast=True``
(default) keeps the dm_env contract without dm_control's per-step bookkeeping;
``fast=False`` is dm_control's own ``Environment.step``. Both give bit-identical
trajectories (``tests/test_env.py``).
"""

from __future__ import annotations

import collections
import math

import dm_env
import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from replication.validation import SEED, ActionError, fail
from replication.world import loops
from replication.world.physics import Physics, make_physics
from replication.world.scenarios import QUAT_Y_SCALE, Scenario, ScenarioError, get
from replication.world.state import WorldState

#: The paper's 10 wheel velocities (written m/s in the paper; the command of the drive).
PAPER_ACTIONS: tuple[float, ...] = (
    -200.0,
    -100.0,
    -50.0,
    -25.0,
    -10.0,
    10.0,
    25.0,
    50.0,
    100.0,
    200.0,
)
#: The paper's largest wheel command, m/s; commands are clipped to +-this.
MAX_COMMAND = loops.MAX_COMMAND
#: The action's name in the action spec and in error messages, and what it may be.
ACTION_NAME = "wheel_velocity_command"
ACTION_ALLOWED = "a finite real number (m/s) or a size-1 array of one"


def wheel_command(action) -> float:
    """The command ``v`` (m/s) of an action: a finite real scalar or a size-1 array of one.

    Raises:
        ActionError: anything else -- a vector (``[1, 2, 3]``), an empty or 2-D array, a
            string, a bool, a complex number, NaN or an infinity -- before anything is
            simulated (nothing is silently taken as its first element).
    """
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        value = float(action[0])  # the usual case, without the conversions below
    elif isinstance(action, (int, float, np.integer, np.floating)) and not isinstance(
        action, (bool, np.bool_)
    ):
        value = float(action)
    else:
        try:
            arr = None if isinstance(action, (str, bytes)) else np.asarray(action)
        except (ValueError, TypeError):  # a ragged nest of lists
            arr = None
        if arr is None or arr.dtype.kind not in "iuf" or arr.size != 1:
            fail(ActionError, ACTION_NAME, action, ACTION_ALLOWED)
        value = float(arr.reshape(-1)[0])
    if not math.isfinite(value):
        fail(ActionError, ACTION_NAME, action, ACTION_ALLOWED + " (must be finite)")
    return value


def true_pitch_limit(scenario: str | Scenario) -> float:
    """The scenario's pitch limit in true-pitch degrees (for plotting true pitch).

    With the authors' quaternion-y reading the limit ``L`` "degrees" is
    ``2 asin(L / (180 / 3.14))`` radians of true pitch (9.75 degrees for the code's 4.873).
    """
    sc = get(scenario)
    if sc.pitch_reading == "true":
        return float(sc.pitch_limit)
    return math.degrees(2.0 * math.asin(min(1.0, sc.pitch_limit / QUAT_Y_SCALE)))


class Balance(base.Task):
    """Keep the pitch reading inside the limit; reward 1 per iteration inside it."""

    def __init__(self, scenario: Scenario, random=None):
        """Initializes the task for a scenario; ``random`` seeds the initial tilt."""
        self.scenario = scenario
        self.state: WorldState | None = None  # set by BalanceEnvironment
        super().__init__(random=random)

    def initialize_episode(self, physics: Physics) -> None:
        """Resets to rest at a tilt drawn uniformly from +-init_tilt degrees.

        Called inside ``Environment.reset``'s ``physics.reset_context()``, as the suite's
        tasks are, so it opens no reset context of its own.
        """
        tilt = self.random.uniform(-self.scenario.init_tilt, self.scenario.init_tilt)
        physics.set_pitch(tilt)
        self.state.after_reset(self.random)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """The wheel command v, m/s."""
        return specs.BoundedArray((1,), np.float64, -MAX_COMMAND, MAX_COMMAND, name=ACTION_NAME)

    def before_step(self, action, physics: Physics) -> None:
        """Passes the command to the wheel servos (:func:`wheel_command` checks it)."""
        self.state.command(wheel_command(action))

    def pitch_reading(self, physics: Physics) -> float:
        """The agent's pitch in this scenario's reading (in the Gazebo world possibly a
        stale message: :func:`replication.world.loops.reading`)."""
        return self.state.reading()

    def in_limit(self, physics: Physics) -> bool:
        """True while ``|pitch reading| < pitch_limit``."""
        return abs(self.pitch_reading(physics)) < self.scenario.pitch_limit

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """Pitch reading, pitch rate, wheel speeds and the IMU quaternion."""
        obs = collections.OrderedDict()
        obs["pitch"] = np.array([self.pitch_reading(physics)])
        obs["pitch_rate"] = np.array([physics.pitch_rate()])
        obs["wheel_speed"] = physics.wheel_speeds()
        obs["orientation"] = physics.orientation()
        return obs

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        """Specs of :meth:`get_observation`."""
        return collections.OrderedDict(
            pitch=specs.Array((1,), np.float64, name="pitch"),
            pitch_rate=specs.Array((1,), np.float64, name="pitch_rate"),
            wheel_speed=specs.Array((2,), np.float64, name="wheel_speed"),
            orientation=specs.Array((4,), np.float64, name="orientation"),
        )

    def get_reward(self, physics: Physics) -> float:
        """1 inside the limit, 0 on the iteration that leaves it."""
        return 1.0 if self.in_limit(physics) else 0.0

    def get_termination(self, physics: Physics):
        """Discount 0 once the pitch leaves the limit, else None (continue)."""
        return None if self.in_limit(physics) else 0.0


class BalanceEnvironment(control.Environment):
    """``control.Environment`` for the balance task with an iteration cap and a fast path.

    ``state`` (:class:`~replication.world.state.WorldState`) is what the loops step.
    ``fast=True`` (default): :meth:`step` is :meth:`advance` wrapped in dm_env TimeSteps.
    ``fast=False``: dm_control's own ``Environment.step`` (for comparison and the
    benchmark).
    """

    def __init__(self, physics: Physics, task: Balance, fast: bool = True):
        """Wraps physics and task; the iteration cap is the scenario's max_iterations."""
        scenario = task.scenario
        super().__init__(
            physics, task, n_sub_steps=scenario.control_period, time_limit=float("inf")
        )
        self._step_limit = scenario.max_iterations  # dm_control's cap (its path)
        self.scenario = scenario
        self.fast = fast
        self.state = WorldState(scenario, physics.data, physics.model)
        physics.state = task.state = self.state

    # --- the loops' side ------------------------------------------------------------------
    def reset_reading(self) -> float:
        """Starts a new episode and returns the first pitch reading (a float).

        The state is :meth:`reset`'s; only the first ``TimeStep`` is not built.
        """
        self._reset_next_step = False
        self._step_count = 0
        with self._physics.reset_context():
            self._task.initialize_episode(self._physics)
        return self.state.reading()

    def reseed(self, seed: int) -> None:
        """Reseeds the task's ``random`` and starts a new session: the next reset draws
        what ``load(..., seed=seed)`` would first draw, and in the Gazebo world no
        previous episode's reading or targets carry over (a seeded reset is reproducible)."""
        self._task.random.seed(seed)
        self.state.forget()

    def reading(self) -> float:
        """The pitch reading the agent sees now (:meth:`WorldState.reading`)."""
        return self.state.reading()

    def pitch_rate(self) -> float:
        """Chassis pitch rate, deg/s (the gyro's y)."""
        return self._physics.pitch_rate()

    def advance(
        self, v: float, network: bool = False, training: bool = False
    ) -> tuple[float, bool, bool]:
        """One iteration at command ``v`` m/s: returns (reading, left_limit, truncated).

        This is :meth:`step` without the ``TimeStep``: rollouts and the pre-fill call it.
        ``network``: the action was a network's (in the Gazebo world its iteration may
        last another number of physics steps: ``network_steps_per_iteration``);
        ``training``: an iteration of a learner's training loop (in the Gazebo world the
        command is then published after the steps: ``publish_after_steps``).
        """
        return self.state.advance(v, network, training)

    # --- dm_env ----------------------------------------------------------------------------
    def reset(self) -> dm_env.TimeStep:
        """Starts a new episode (dm_env contract)."""
        if not self.fast:
            return super().reset()
        r = self.reset_reading()
        return dm_env.TimeStep(dm_env.StepType.FIRST, None, None, self._observation(r))

    def _observation(self, r: float) -> collections.OrderedDict:
        """:meth:`Balance.get_observation` given the pitch reading."""
        obs = self._task.get_observation(self._physics)
        obs["pitch"] = np.array([r])
        return obs

    def step(self, action) -> dm_env.TimeStep:
        """Advances one iteration (dm_env contract); fast path unless ``fast=False``."""
        if not self.fast:
            ts = super().step(action)
            if ts.last() and ts.discount == 1.0 and not self._task.in_limit(self._physics):
                # dm_control lets the step limit win; leaving the limit is a termination.
                ts = ts._replace(discount=0.0)
            return ts
        if self._reset_next_step:
            return self.reset()
        r, out, truncated = self.advance(wheel_command(action))
        self._step_count = self.iteration
        obs = self._observation(r)
        if out or truncated:
            self._reset_next_step = True
            return dm_env.TimeStep(
                dm_env.StepType.LAST, 0.0 if out else 1.0, 0.0 if out else 1.0, obs
            )
        return dm_env.TimeStep(dm_env.StepType.MID, 1.0, 1.0, obs)

    @property
    def iteration(self) -> int:
        """Iterations taken in the current episode."""
        return int(self.state.world.iteration)


def load(
    scenario: str | Scenario = "paper",
    seed: int | np.random.RandomState | None = None,
    fast: bool = True,
    **overrides,
) -> BalanceEnvironment:
    """Suite-style loader: the balance task for a scenario, overrides by field name.

    Args:
        scenario: a registered name (``paper``, ``gazebo``, ``original-code``,
            ``learnable``, ``upright-com``) or a :class:`~replication.world.scenarios.Scenario`.
        seed: seeds the task's ``random`` (the initial tilt; in ``gazebo`` also the drawn
            iteration lengths and stale readings), the only randomness.
        fast: use the fast stepping path (same trajectories, less overhead).
        **overrides: any :class:`Scenario` field by name, e.g. ``control_period=10``.

    Raises:
        ScenarioError: unknown scenario or field, or a value outside its range, before
            anything is compiled or simulated.
    """
    sc = get(scenario, **overrides)
    if not (seed is None or isinstance(seed, np.random.RandomState) or SEED.accepts(seed)):
        fail(ScenarioError, "seed", seed, f"{SEED.allowed()}, a RandomState or None", "argument")
    physics = make_physics(sc)
    task = Balance(sc, random=seed)
    return BalanceEnvironment(physics, task, fast=fast)
