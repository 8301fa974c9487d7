"""A Gymnasium adapter of the balance task: ``replication/BalanceRobot-v0``.

Wraps :func:`replication.env.load` and steps it through the allocation-free
:meth:`~replication.env.BalanceEnvironment.advance`, so a Gymnasium step is one agent
iteration of the scenario::

    import gymnasium
    import replication  # registers the id

    env = gymnasium.make("replication/BalanceRobot-v0", scenario="learnable", control_period=10)
    obs, info = env.reset(seed=0)

* Actions (``actions=``): ``"discrete"`` (default), ``Discrete(10)`` indexing the paper's
  ten wheel velocities :data:`PAPER_ACTIONS` (m/s); ``"continuous"``, ``Box(-200, 200,
  (1,))`` m/s; ``"normalized"``, ``Box(-1, 1, (1,))`` times 200 m/s (what the
  Gymnasium and SB3 checkers recommend for continuous learners). An action outside the
  action space (index -1 or 10, 2.7, a bool, a string, a value beyond the box, a shape
  other than ``(1,)``) raises :class:`~replication.validation.ActionError`.
* Observation: ``Box`` float32 of ``[pitch reading]`` (the paper's and the notebook's one
  input), or ``[pitch reading, pitch rate (deg/s)]`` with ``pitch_rate=True`` (the rate is
  clipped to +-:data:`PITCH_RATE_BOUND`, which no trajectory comes near).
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

from replication import env as env_lib
from replication.env import PAPER_ACTIONS
from replication.scenarios import Scenario
from replication.validation import (
    RENDER_HEIGHT,
    RENDER_WIDTH,
    SEED,
    ActionError,
    OrNone,
    ReplicationError,
    fail,
)

#: The paper's action set: wheel velocities in m/s (Section IV, "10 actions").
ACTION_KINDS = ("discrete", "continuous", "normalized")
#: Observation bound on the pitch rate, deg/s (random +-200 m/s commands reach ~1100).
PITCH_RATE_BOUND = 1e5


class BalanceRobotEnv(gymnasium.Env):
    """The paper's balance task for one scenario, as a Gymnasium environment.

    Args:
        scenario: a registered scenario name or a :class:`~replication.scenarios.Scenario`.
        actions: ``"discrete"`` (the paper's 10 velocities), ``"continuous"`` (m/s) or
            ``"normalized"`` (-1..1, times 200 m/s).
        pitch_rate: also observe the pitch rate, deg/s.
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
        scenario: str | Scenario = "paper",
        actions: str = "discrete",
        pitch_rate: bool = False,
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
        # Bounds: the true pitch is an asin in [-90, 90]; quat-y "degrees" are y * 180/3.14.
        bound = 90.0 if self.scenario.pitch_reading == "true" else env_lib.quat_y_reading(1.0)
        low, high = [-bound], [bound]
        if self._pitch_rate:
            low.append(-PITCH_RATE_BOUND)
            high.append(PITCH_RATE_BOUND)
        self.observation_space = spaces.Box(
            np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
        )

    # --- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode; ``seed`` reseeds the initial-tilt generator."""
        OrNone(SEED).check("seed", seed, ReplicationError, "argument")
        super().reset(seed=seed)
        if seed is not None:
            self._env.reseed(seed)
        reading = self._env.reset_reading()
        return self._observe(reading), self._info()

    def step(self, action):
        """One agent iteration: (observation, reward, terminated, truncated, info)."""
        v = self._command(action)
        reading, out, truncated = self._env.advance(v)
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
            rate = min(max(self._env.pitch_rate(), -PITCH_RATE_BOUND), PITCH_RATE_BOUND)
            return np.array([reading, rate], dtype=np.float32)
        return np.array([reading], dtype=np.float32)

    def _info(self) -> dict:
        return {"iteration": self._env.iteration}
