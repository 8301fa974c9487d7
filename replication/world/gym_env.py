"""A Gymnasium adapter of the balance task: ``replication/BalanceRobot-v0``.

Wraps :func:`replication.env.load` and steps it through the allocation-free
:meth:`~replication.env.BalanceEnvironment.advance`, so a Gymnasium step is one agent
iteration of the scenario::

    import gymnasium
    import replication  # registers the id

    env = gymnasium.make("replication/BalanceRobot-v0")  # scenario "learnable"
    env = gymnasium.make("replication/BalanceRobot-v0", pitch_rate=True, normalize=True)
    obs, info = env.reset(seed=0)

* Scenario (``scenario=``, default ``"learnable"``): any registered scenario, with any of
  its fields overridden by keyword (``control_period=10``). The default is the one in
  which something can be learned: ``learnable`` is ``paper`` without the diff-drive
  plugin's 10 Hz command hold, and the paper's learners and SB3 PPO
  (``examples/ppo_balance.py``) reach full-length episodes in it. In ``paper`` itself
  (every command held for 0.1 s while the robot falls out of +-5 deg within about 10
  iterations) nothing learns; pass ``scenario="paper"`` to see that.

* Actions (``actions=``): ``"discrete"`` (default), ``Discrete(10)`` indexing the paper's
  ten wheel velocities :data:`PAPER_ACTIONS` (m/s); ``"continuous"``, ``Box(-200, 200,
  (1,))`` m/s; ``"normalized"``, ``Box(-1, 1, (1,))`` times 200 m/s (what the
  Gymnasium and SB3 checkers recommend for continuous learners). An action outside the
  action space (index -1 or 10, 2.7, a bool, a string, a value beyond the box, a shape
  other than ``(1,)``) raises :class:`~replication.validation.ActionError`.
* Observation: ``Box`` float32 of ``[pitch reading]`` (the paper's and the notebook's one
  input), or ``[pitch reading, pitch rate (deg/s)]`` with ``pitch_rate=True``. The bounds
  are the values an episode can reach, not merely what the quantities could be: the
  pitch rate is bounded by +-:data:`PITCH_RATE_BOUND` deg/s, and the pitch reading by
  the limit plus what that rate can add in one iteration (the last, terminal reading of
  an episode lies beyond the limit), at most the reading's range (90 deg true pitch,
  180/3.14 quaternion-y). Observations are clipped into the box; with 1 ms iterations
  (every registered scenario) nothing reaches its bound, so nothing is clipped.
  ``normalize=True`` divides each component by its bound: observations in [-1, 1], the
  space ``Box(-1, 1)`` (the pitch rate in deg/s is otherwise hundreds of times larger
  than the pitch, which off-the-shelf value learners such as SB3's DQN do not undo).
* Reward 1 for every iteration inside the limit; the iteration that leaves it is
  ``terminated`` with reward 0; ``truncated`` after ``max_iterations``.
* Seeding: ``reset(seed=s)`` reseeds the task's ``random`` (the initial tilt), so the
  episodes are those of ``env.load(scenario, seed=s)``.
* ``render_mode="rgb_array"``: the ``tracking`` camera through dm_control's renderer
  (headless EGL; :mod:`replication` sets ``MUJOCO_GL=egl`` unless already set).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from replication.validation import (
    RENDER_HEIGHT,
    RENDER_WIDTH,
    SEED,
    ActionError,
    OrNone,
    ReplicationError,
    fail,
)
from replication.world import task as env_lib
from replication.world.physics import quat_y_reading
from replication.world.scenarios import Scenario
from replication.world.scenarios import get as get_scenario
from replication.world.task import PAPER_ACTIONS

#: The paper's action set: wheel velocities in m/s (Section IV, "10 actions").
ACTION_KINDS = ("discrete", "continuous", "normalized")
#: Observation bound on the pitch rate, deg/s. Random and bang-bang +-200 m/s commands
#: reach about 1100-1450 deg/s with the registered scenarios' 1 ms iterations
#: (``tests/test_gym.py`` checks they stay inside it); iterations of 10 physics steps or
#: more (``control_period=10``) can exceed it in the iterations before the fall, and are
#: clipped.
PITCH_RATE_BOUND = 2000.0


def max_iteration_seconds(scenario: Scenario) -> float:
    """The longest iteration of a scenario, s: ``control_period`` physics steps, or in a
    stepwise world the most steps its ``steps_per_iteration`` histogram allows."""
    steps = scenario.control_period
    if scenario.steps_per_iteration:
        weights = scenario.steps_per_iteration
        steps = max(steps, max(k for k, w in enumerate(weights) if w > 0))
    return steps * scenario.physics_dt


def pitch_bound(scenario: str | Scenario) -> float:
    """The bound of the observed pitch reading: the limit plus what
    :data:`PITCH_RATE_BOUND` adds in the longest iteration (in the reading's units), at
    most the reading's range (true pitch: an asin, +-90 deg; quaternion-y: +-180/3.14)."""
    sc = get_scenario(scenario)
    overshoot = PITCH_RATE_BOUND * max_iteration_seconds(sc)  # true degrees
    if sc.pitch_reading == "true":
        return min(90.0, sc.pitch_limit + overshoot)
    # q_y = sin(theta / 2): a reading changes by at most half a true degree per degree
    reading_range = quat_y_reading(1.0)
    per_degree = reading_range * math.radians(0.5)
    return min(reading_range, sc.pitch_limit + overshoot * per_degree)


class BalanceRobotEnv(gymnasium.Env):
    """The paper's balance task for one scenario, as a Gymnasium environment.

    Args:
        scenario: a registered scenario name or a :class:`~replication.world.scenarios.Scenario`
            (default ``learnable``, in which the paper's learners and PPO can balance).
        actions: ``"discrete"`` (the paper's 10 velocities), ``"continuous"`` (m/s) or
            ``"normalized"`` (-1..1, times 200 m/s).
        pitch_rate: also observe the pitch rate, deg/s.
        normalize: divide each observation by its bound (observations in [-1, 1]).
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: (height, width) of rendered frames, at most the offscreen framebuffer
            (480, 640).
        **overrides: any scenario field by name (``control_period=10``, ...).

    Raises:
        ScenarioError: unknown scenario or field, or a bad value (before compiling).
        ValueError: unknown ``actions`` or ``render_mode``, or a ``render_size`` larger
            than the framebuffer (a :class:`~replication.validation.ReplicationError`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | Scenario = "learnable",
        actions: str = "discrete",
        pitch_rate: bool = False,
        normalize: bool = False,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 320),
        **overrides: Any,
    ):
        if actions not in ACTION_KINDS:
            raise ValueError(f"actions is {actions!r}; allowed: {', '.join(ACTION_KINDS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode is {render_mode!r}; allowed: None, rgb_array")
        if not (
            isinstance(render_size, (tuple, list))
            and len(render_size) == 2
            and RENDER_HEIGHT.accepts(render_size[0])
            and RENDER_WIDTH.accepts(render_size[1])
        ):
            allowed = f"(height, width), {RENDER_HEIGHT.allowed()} and {RENDER_WIDTH.allowed()}"
            fail(ReplicationError, "render_size", render_size, allowed, "option")
        self._env = env_lib.load(scenario, seed=None, fast=True, **overrides)
        self.scenario = self._env.scenario
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self.metadata = dict(
            self.metadata, render_fps=int(round(1.0 / self.scenario.iteration_seconds))
        )
        self._discrete = actions == "discrete"
        self._scale = 1.0 if actions == "continuous" else env_lib.MAX_COMMAND
        self._pitch_rate = bool(pitch_rate)

        if self._discrete:
            self.action_space = spaces.Discrete(len(PAPER_ACTIONS))
        else:
            m = env_lib.MAX_COMMAND / self._scale
            self.action_space = spaces.Box(-m, m, shape=(1,), dtype=np.float32)
        bounds = [pitch_bound(self.scenario)]
        if self._pitch_rate:
            bounds.append(PITCH_RATE_BOUND)
        self._bound = np.array(bounds, dtype=np.float32)
        self._normalize = bool(normalize)
        high = np.ones_like(self._bound) if self._normalize else self._bound.copy()
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self._ended: str | None = None  # "terminated" / "truncated" until the next reset

    # --- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode; ``seed`` (an int or a numpy integer) reseeds the initial-tilt
        generator."""
        OrNone(SEED).check("seed", seed, ReplicationError, "argument")
        seed = None if seed is None else int(seed)  # Gymnasium's seeding takes an int only
        super().reset(seed=seed)
        self._ended = None
        if seed is not None:
            self._env.reseed(seed)
        reading = self._env.reset_reading()
        return self._observe(reading), self._info()

    def step(self, action):
        """One agent iteration: (observation, reward, terminated, truncated, info).

        Raises:
            gymnasium.error.ResetNeeded: the episode ended (terminated or truncated) and
                :meth:`reset` was not called since.
        """
        if self._ended is not None:
            raise gymnasium.error.ResetNeeded(
                f"the episode {self._ended} at iteration {self._env.iteration}: "
                "call reset() before step()"
            )
        v = self._command(action)
        reading, out, truncated = self._env.advance(v)
        if out or truncated:
            self._ended = "terminated" if out else "truncated"
        return self._observe(reading), 0.0 if out else 1.0, out, truncated, self._info()

    def render(self):
        """An RGB frame of the ``tracking`` camera (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        height, width = self.render_size
        return self._env.physics.render(height=height, width=width, camera_id="tracking")

    # --- helpers ---------------------------------------------------------------------------
    @property
    def dm_env(self) -> env_lib.BalanceEnvironment:
        """The wrapped dm_control environment (its physics, task and scenario)."""
        return self._env

    def _command(self, action) -> float:
        """The wheel command (m/s) of an action of :attr:`action_space`, else ActionError."""
        space = self.action_space
        if self._discrete:
            if isinstance(action, (bool, np.bool_)) or not space.contains(action):
                fail(
                    ActionError, "wheel_velocity_index", action, f"an integer in [0, {space.n - 1}]"
                )
            return PAPER_ACTIONS[int(action)]
        try:
            arr = None if isinstance(action, (str, bytes)) else np.asarray(action)
        except (ValueError, TypeError):  # a ragged nest of lists
            arr = None
        ok = arr is not None and arr.dtype.kind in "iuf" and arr.shape == space.shape
        v = float(arr[0]) if ok else math.nan
        if not (math.isfinite(v) and float(space.low[0]) <= v <= float(space.high[0])):
            lo, hi = float(space.low[0]), float(space.high[0])
            allowed = f"an array of shape (1,), finite, in [{lo:g}, {hi:g}]"
            fail(ActionError, env_lib.ACTION_NAME, action, allowed)
        return v * self._scale

    def _observe(self, reading: float) -> np.ndarray:
        if self._pitch_rate:
            obs = np.array([reading, self._env.pitch_rate()], dtype=np.float32)
        else:
            obs = np.array([reading], dtype=np.float32)
        np.clip(obs, -self._bound, self._bound, out=obs)
        if self._normalize:
            obs /= self._bound
            np.clip(obs, -1.0, 1.0, out=obs)  # float32 rounding of the quotient
        return obs

    def _info(self) -> dict:
        return {"iteration": self._env.iteration}
