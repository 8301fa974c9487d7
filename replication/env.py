"""The balance-robot domain: a dm_control task of the paper's two-wheeled robot.

Reads like a dm_control suite domain (``suite/cartpole.py``): a :class:`Physics` of
named accessors, a :class:`Balance` task, and :func:`load`, which returns a
:class:`BalanceEnvironment` (a ``control.Environment``) for a scenario.

The task (paper, Section III and Algorithm 1): keep the pitch reading inside
``scenario.pitch_limit``. Reward 1 for every iteration that ends inside the limit;
the iteration that leaves it ends the episode with reward 0 and discount 0. The -100
penalty of Algorithm 1 is the agents' business (their update rule), not the
environment's. The episode is truncated (discount 1) after ``max_iterations``.

The action is the diff-drive command ``v`` in m/s (``cmd_vel.linear.x``); both wheels
are velocity-servoed to ``v / wheel radius`` with the scenario's torque limit. With a
non-zero ``command_hold`` the servo targets change only every ``command_hold`` seconds
of simulated time, as the Gazebo plugin's 10 Hz update did.

Speed: ``control.Environment.step`` costs tens of microseconds per iteration on top of
the physics (task callbacks, observation dict, spec bookkeeping). ``BalanceEnvironment``
in its default ``fast=True`` mode keeps the dm_env contract but advances MuJoCo with one
``mj_step(..., nstep=control_period)`` and reads pitch straight from ``qpos``;
:meth:`BalanceEnvironment.advance` is the allocation-free core that training loops call.
Both paths give bit-identical trajectories (``tests/test_env.py``).
"""

from __future__ import annotations

import collections
import contextlib
import math

import dm_env
import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from replication import model
from replication.gazebo import GazeboWorld
from replication.scenarios import QUAT_Y_SCALE, Scenario, ScenarioError, get
from replication.validation import SEED, ActionError, fail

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
MAX_COMMAND = 200.0
#: The action's name in the action spec and in error messages, and what it may be.
ACTION_NAME = "wheel_velocity_command"
ACTION_ALLOWED = "a finite real number (m/s) or a size-1 array of one"
#: Degrees per radian (the true pitch and the pitch rate are read in degrees).
RAD2DEG = 180.0 / math.pi
_DISABLE_ACTUATION = int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
_mj_step = mujoco.mj_step


def true_pitch_deg(w: float, x: float, y: float, z: float) -> float:
    """Pitch (rotation about body y, Z-Y-X Euler) of a unit quaternion, degrees."""
    s = 2.0 * (w * y - z * x)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.asin(s) * RAD2DEG


def quat_y_reading(y: float) -> float:
    """The authors' pitch "degrees": ``imu.orientation.y * 180 / 3.14``."""
    return y * QUAT_Y_SCALE


def clip_command(v: float) -> float:
    """The wheel command clipped to +-:data:`MAX_COMMAND` m/s."""
    return MAX_COMMAND if v > MAX_COMMAND else (-MAX_COMMAND if v < -MAX_COMMAND else v)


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


class CommandHold:
    """The diff-drive plugin's update clock: with a ``period`` > 0 s, a new wheel command
    takes effect only once every ``period`` s of simulated time (the plugin's 10 Hz
    ``updateRate``); in between, the previous one is held. ``period`` 0: no hold."""

    def __init__(self, period: float):
        """A clock that is due at once (time 0)."""
        self.period = period
        self.next_update = 0.0

    def reset(self) -> None:
        """A new episode: the first command takes effect at once."""
        self.next_update = 0.0

    def due(self, t: float) -> bool:
        """True if a command issued at simulated time ``t`` takes effect (the clock then
        moves on by one period); False while the previous command is held."""
        if t + 1e-9 < self.next_update:
            return False
        self.next_update += self.period
        return True


class Physics(dm_mujoco.Physics):
    """Physics of the balance robot, with named accessors (all read by name).

    In a stepwise scenario (:attr:`Scenario.stepwise`) ``world`` is the environment's
    :class:`~replication.gazebo.GazeboWorld`: :meth:`step` then runs one iteration of it
    (the iteration's own number of physics steps, each with the plugins' per-step work)
    and :meth:`reset_context` lets it keep what a reset does not erase.
    """

    world: GazeboWorld | None = None

    def step(self, nstep: int = 1) -> None:
        """dm_control's ``step``; in a stepwise scenario one iteration of the world
        (``nstep``, dm_control's fixed sub-step count, is then not used)."""
        if self.world is None:
            super().step(nstep)
        else:
            self.world.iterate()

    def orientation(self) -> np.ndarray:
        """Chassis orientation quaternion (w, x, y, z), as the IMU reports it."""
        return self.named.data.qpos["root"][3:7].copy()

    def pitch(self) -> float:
        """True chassis pitch, degrees (positive: top leans forward, +x)."""
        return true_pitch_deg(*self.named.data.qpos["root"][3:7])

    def pitch_quat_y(self) -> float:
        """Pitch as the authors' code read it: quaternion y * 180 / 3.14."""
        return quat_y_reading(float(self.named.data.qpos["root"][5]))

    def pitch_reading(self, reading: str) -> float:
        """Pitch in the scenario's reading: ``true`` or ``quat_y``."""
        return self.pitch() if reading == "true" else self.pitch_quat_y()

    def pitch_rate(self) -> float:
        """Chassis angular velocity about its own y axis, degrees/s (the gyro's y)."""
        return float(self.named.data.qvel["root"][4]) * RAD2DEG

    def wheel_speeds(self) -> np.ndarray:
        """Wheel joint speeds (left, right) relative to the chassis, rad/s."""
        return np.array(
            [self.named.data.qvel["left_wheel"][0], self.named.data.qvel["right_wheel"][0]]
        )

    def _chassis_rotation(self) -> np.ndarray:
        """Chassis rotation matrix from ``qpos`` (current even right after ``mj_step``)."""
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, self.named.data.qpos["root"][3:7])
        return mat.reshape(3, 3)

    @staticmethod
    def _heading(rot: np.ndarray) -> np.ndarray:
        heading = rot[:, 0].copy()
        heading[2] = 0.0
        norm = np.linalg.norm(heading)
        return heading / norm if norm > 0 else heading

    def base_speed(self) -> float:
        """Forward speed of the chassis origin along its heading, m/s."""
        vel = self.named.data.qvel["root"][:3]  # world-frame linear velocity
        return float(vel @ self._heading(self._chassis_rotation()))

    def axle_speeds(self) -> np.ndarray:
        """Forward ground speed of each wheel centre (left, right) along the heading, m/s."""
        rot = self._chassis_rotation()
        heading = self._heading(rot)
        qvel = self.named.data.qvel["root"]
        omega = rot @ qvel[3:6]  # the free joint's angular velocity is in the body frame
        offsets = rot @ self.named.model.body_pos[["left_wheel", "right_wheel"]].T
        vel = qvel[:3][:, None] + np.cross(omega, offsets.T).T
        return heading @ vel

    def wheel_slip(self) -> np.ndarray:
        """Rim speed minus axle ground speed per wheel (left, right), m/s; 0 = rolling."""
        spin = self.wheel_speeds() + self.named.data.qvel["root"][4]
        return spin * model.WHEEL_RADIUS - self.axle_speeds()

    def command(self) -> np.ndarray:
        """Current servo targets as wheel surface speeds (left, right), m/s."""
        return self.named.data.ctrl[["left_wheel", "right_wheel"]] * model.WHEEL_RADIUS

    def rest_sink(self) -> float:
        """Depth, m, the wheels sink into the floor when the upright robot rests on them.

        Found once per model by bisection: the depth at which the contact normal forces
        of the upright robot at rest carry its weight. It is not ``g m / kp`` (2.3 mm):
        MuJoCo softens the direct ``solref`` by the default impedance ``solimp``, and
        the robot placed 2.3 mm deep would start with twice its weight on the floor.
        """
        return self._rest()[0]

    def _rest(self) -> tuple[float, int]:
        """(rest sink, qpos address of the root joint), computed once per model."""
        cached = getattr(self, "_rest_cache", None)
        if cached is not None and cached[0] is self.model.ptr:
            return cached[1]
        m = self.model.ptr
        scratch = mujoco.MjData(m)
        adr = int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")])
        weight = float(np.sum(m.body_mass)) * -float(m.opt.gravity[2])
        force = np.zeros(6)

        def excess(sink: float) -> float:
            scratch.qpos[:] = 0.0
            scratch.qvel[:] = 0.0
            scratch.qpos[adr : adr + 7] = _axle_pose(0.0, sink)
            mujoco.mj_forward(m, scratch)
            total = 0.0
            for i in range(scratch.ncon):
                mujoco.mj_contactForce(m, scratch, i, force)
                total += force[0]
            return total - weight

        lo, hi = 0.0, 3.0 * -float(m.opt.gravity[2]) * model.WHEEL_LOAD / model.CONTACT_KP
        for _ in range(48):
            mid = 0.5 * (lo + hi)
            if excess(mid) > 0.0:
                hi = mid
            else:
                lo = mid
        sink = 0.5 * (lo + hi)
        self._rest_cache = (self.model.ptr, (sink, adr))
        return sink, adr

    def set_pitch(self, pitch_deg: float) -> None:
        """Places the robot at rest, pitched about its axle, wheels on the floor.

        The axle sits :meth:`rest_sink` below one wheel radius, so that the floor carries
        the robot's weight from the first step (no bounce).
        """
        data = self.data
        sink, adr = self._rest()
        data.qpos[:] = 0.0
        data.qpos[adr : adr + 7] = _axle_pose(math.radians(pitch_deg), sink)
        data.qvel[:] = 0.0
        data.ctrl[:] = 0.0

    #: Physics steps of the episodes before the current one (see :meth:`steps_taken`).
    _steps_before = 0

    def steps_taken(self) -> int:
        """MuJoCo steps taken since this physics was made: each reset adds the finished
        episode's ``data.time / timestep``, so every step counts however an iteration
        was stepped (one ``mj_step`` call of ``nstep`` or a step at a time)."""
        return self._steps_before + round(self.data.time / self.model.opt.timestep)

    @contextlib.contextmanager
    def reset_context(self):
        """dm_control's reset context without its first ``mj_forward``.

        ``Physics.reset`` runs ``mj_forward`` on the default state before the block sets
        the real one; the block here only sets ``qpos``/``qvel``/``ctrl`` and the exit
        (``after_reset``) runs ``mj_forward`` on the state it set. Derived quantities
        (``xpos``, contacts, sensors) inside the block are therefore not those of the
        default state: read them after the block.
        """
        self._steps_before = self.steps_taken()
        if self.world is not None:
            self.world.before_reset()
        mujoco.mj_resetData(self.model.ptr, self.data.ptr)
        yield self
        self.after_reset()

    def after_reset(self) -> None:
        """``mj_forward`` with actuation disabled, as dm_control's, minus its overhead.

        dm_control wraps the call in ``model.disable('actuation')`` and a warnings check
        (``check_invalid_state``); the fast path never checks warnings, and the rest
        state set by :meth:`set_pitch` cannot raise one.
        """
        opt = self.model.ptr.opt
        flags = opt.disableflags
        opt.disableflags = flags | _DISABLE_ACTUATION
        try:
            mujoco.mj_forward(self.model.ptr, self.data.ptr)
        finally:
            opt.disableflags = flags


#: The mean axle in the chassis frame, m (URDF joint origins, 0.001 m above the base).
_AXLE = np.array(
    [
        0.5 * (model.LEFT_WHEEL_POS[0] + model.RIGHT_WHEEL_POS[0]),
        0.0,
        model.LEFT_WHEEL_POS[2] - model.CHASSIS_ABOVE_FOOTPRINT,
    ]
)


def _axle_pose(theta: float, sink: float) -> np.ndarray:
    """Free-joint pose (x y z, w x y z) of the chassis pitched by ``theta`` rad about
    the mean axle, with the axle at (0, 0, wheel radius - sink) in the world."""
    c, s = math.cos(theta), math.sin(theta)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    pose = np.empty(7)
    pose[:3] = (0.0, 0.0, model.WHEEL_RADIUS - sink)
    pose[:3] -= rot_y @ _AXLE
    pose[3:] = (math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0)
    return pose


class Balance(base.Task):
    """Keep the pitch reading inside the limit; reward 1 per iteration inside it."""

    def __init__(self, scenario: Scenario, random=None):
        """Initializes the task for a scenario; ``random`` seeds the initial tilt."""
        self.scenario = scenario
        self.hold = CommandHold(scenario.command_hold)
        self.world: GazeboWorld | None = None  # set by BalanceEnvironment if stepwise
        super().__init__(random=random)

    def initialize_episode(self, physics: Physics) -> None:
        """Resets to rest at a tilt drawn uniformly from +-init_tilt degrees.

        Called inside ``Environment.reset``'s ``physics.reset_context()``, as the suite's
        tasks are, so it opens no reset context of its own.
        """
        tilt = self.random.uniform(-self.scenario.init_tilt, self.scenario.init_tilt)
        physics.set_pitch(tilt)
        self.hold.reset()
        if self.world is not None:
            self.world.after_reset(self.random)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """The wheel command v, m/s."""
        return specs.BoundedArray(
            (1,), np.float64, -MAX_COMMAND, MAX_COMMAND, name="wheel_velocity_command"
        )

    def apply_command(self, physics: Physics, v: float) -> None:
        """Sets both servo targets to v / r, honouring the plugin's command hold."""
        if self.hold.period > 0.0 and not self.hold.due(physics.data.time):
            return
        target = clip_command(v) / model.WHEEL_RADIUS
        physics.data.ctrl[0] = target
        physics.data.ctrl[1] = target

    def before_step(self, action, physics: Physics) -> None:
        """Passes the command to the wheel servos (:func:`wheel_command` checks it)."""
        value = wheel_command(action)
        if self.world is not None:
            self.world.command(clip_command(value))
        else:
            self.apply_command(physics, value)

    def pitch_reading(self, physics: Physics) -> float:
        """The agent's pitch in this scenario's reading (in a stepwise scenario the
        world's, which may be a stale message: :meth:`GazeboWorld.reading`)."""
        if self.world is not None:
            return self.world.reading()
        return physics.pitch_reading(self.scenario.pitch_reading)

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

    ``fast=True`` (default): :meth:`step` advances MuJoCo once per iteration with
    ``mj_step(nstep=control_period)`` and reads pitch from ``qpos``. ``fast=False``:
    dm_control's own ``Environment.step`` (for comparison and the benchmark).
    """

    def __init__(self, physics: Physics, task: Balance, fast: bool = True):
        """Wraps physics and task; the iteration cap is the scenario's max_iterations."""
        scenario = task.scenario
        super().__init__(
            physics, task, n_sub_steps=scenario.control_period, time_limit=float("inf")
        )
        self._step_limit = scenario.max_iterations
        self.scenario = scenario
        self.fast = fast
        self._model_ptr = physics.model.ptr
        self._data_ptr = physics.data.ptr
        self._qpos = physics.data.qpos
        self._qadr = int(physics.model.jnt_qposadr[physics.model.name2id("root", "joint")])
        self._quat_y = scenario.pitch_reading == "quat_y"
        self._limit = scenario.pitch_limit
        self._nstep = scenario.control_period
        self._iteration = 0
        self._ctrl = physics.data.ctrl
        self._qvel = physics.data.qvel
        self._vadr = int(physics.model.jnt_dofadr[physics.model.name2id("root", "joint")])
        left, right = (
            int(physics.model.jnt_dofadr[physics.model.name2id(w, "joint")])
            for w in ("left_wheel", "right_wheel")
        )
        if right != left + 1:  # the observation copies the two wheel speeds as one slice
            raise ValueError("the wheel joints' dofs must be adjacent (left, right)")
        # Live views (never handed out: the observation copies them).
        self._quat = self._qpos[self._qadr + 3 : self._qadr + 7]
        self._wheels = self._qvel[left : left + 2]
        self._rate_index = self._vadr + 4  # the free joint's angular velocity about body y
        self.world = (
            GazeboWorld(scenario, self._model_ptr, self._data_ptr, self._fresh_reading)
            if scenario.stepwise
            else None
        )
        physics.world = task.world = self.world
        self.advance = self._make_stepwise_advance() if self.world else self._make_advance()
        self._built_advance = self.advance

    def c_iterations(self) -> bool:
        """True if the learners' C loops (:mod:`replication.kernel`) can run this
        environment's iterations: ``control_period`` plain ``mj_step`` calls at one servo
        target (no command hold on simulated time) or a Gazebo world's iteration, and
        :meth:`advance` not replaced (a wrapper must see every iteration)."""
        plain = self.world is None and not self.scenario.command_hold > 0.0
        return (plain or self.world is not None) and self.advance is self._built_advance

    def servo_target(self, v: float) -> float:
        """The wheel servos' target for command ``v`` m/s: clipped, over the radius (as
        :meth:`advance` computes it)."""
        hi, lo = MAX_COMMAND, -MAX_COMMAND
        v = hi if v > hi else (lo if v < lo else v)
        return v / model.WHEEL_RADIUS

    # --- the allocation-free core -------------------------------------------------------
    def reset_reading(self) -> float:
        """Starts a new episode and returns the first pitch reading (a float).

        The state is :meth:`reset`'s; only the first ``TimeStep`` is not built.
        """
        self._reset_next_step = False
        self._step_count = 0
        self._iteration = 0
        with self._physics.reset_context():
            self._task.initialize_episode(self._physics)
        return self.reading()

    def reseed(self, seed: int) -> None:
        """Reseeds the task's ``random`` and starts a new session: the next reset draws
        what ``load(..., seed=seed)`` would first draw, and in a stepwise scenario no
        previous episode's reading or targets carry over (a seeded reset is reproducible)."""
        self._task.random.seed(seed)
        if self.world is not None:
            self.world.forget()

    def reading(self) -> float:
        """The pitch reading the agent sees now: the current pitch in the scenario's
        reading, or in a stepwise scenario the world's (a stale message right after a
        paused reset, :meth:`replication.gazebo.GazeboWorld.reading`)."""
        if self.world is not None:
            return self.world.reading()
        return self._fresh_reading()

    def _fresh_reading(self) -> float:
        """Current pitch in the scenario's reading, from ``qpos`` (always current)."""
        if self._quat_y:
            return quat_y_reading(float(self._quat[2]))
        return true_pitch_deg(*self._quat.tolist())

    def pitch_rate(self) -> float:
        """Chassis pitch rate, deg/s (the gyro's y): :meth:`Physics.pitch_rate` from the
        raw array, for the learners' state and the observations."""
        return float(self._qvel[self._rate_index]) * RAD2DEG

    def advance(self, v: float) -> tuple[float, bool, bool]:
        """One iteration at command ``v`` m/s: returns (reading, left_limit, truncated).

        This is :meth:`step` without the ``TimeStep``: the training loops call it. The
        instance's ``advance`` is the closure :meth:`_make_advance` builds (the same
        arithmetic with every lookup bound once); this method documents it.
        """
        return self.advance(v)

    def _make_advance(self):
        """:meth:`advance` as a closure over the live arrays (no attribute look-ups).

        Built once per environment from the scenario's fields: a per-scenario variant of
        the iteration (another reading, another command path, extra physics per step)
        is one more field read here and one more branch bound below, so the common path
        stays as short as it is. The command hold is the task's :class:`CommandHold`
        (called only when the scenario holds commands); the clip and the reading are
        :func:`clip_command`, :func:`quat_y_reading` and :func:`true_pitch_deg`, inlined
        because a call per iteration costs measurably (``bench/env_speed.py``);
        ``tests/test_env.py`` checks both paths give the same trajectories.
        """
        ctrl, quat = self._ctrl, self._quat
        m, d, nstep = self._model_ptr, self._data_ptr, self._nstep
        hold, due = self.scenario.command_hold > 0.0, self._task.hold.due
        quat_y, limit, cap = self._quat_y, self._limit, self._step_limit
        radius, step, asin, tolist = model.WHEEL_RADIUS, _mj_step, math.asin, quat.tolist
        hi, lo, scale, deg = MAX_COMMAND, -MAX_COMMAND, QUAT_Y_SCALE, RAD2DEG

        def advance(v: float) -> tuple[float, bool, bool]:
            if not hold or due(d.time):  # Balance.apply_command, inlined
                v = hi if v > hi else (lo if v < lo else v)
                ctrl[0] = ctrl[1] = v / radius
            step(m, d, nstep)
            it = self._iteration + 1
            self._iteration = it
            if quat_y:  # quat_y_reading, inlined
                r = float(quat[2]) * scale
            else:  # true_pitch_deg, inlined
                w, x, y, z = tolist()
                s = 2.0 * (w * y - z * x)
                r = asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)) * deg
            out = not (-limit < r < limit)
            return r, out, (not out) and it >= cap

        return advance

    def _make_stepwise_advance(self):
        """:meth:`advance` in a stepwise scenario: the command to the world, one iteration
        of it (a drawn number of physics steps with the plugins' per-step work), and the
        reading the loop then gets (:class:`replication.gazebo.GazeboWorld`). dm_control's
        path makes the same calls in the same order (``Balance.before_step``,
        ``Physics.step``, ``Balance.pitch_reading``), so both stay bit-identical."""
        world = self.world
        command, iterate, reading = world.command, world.iterate, world.reading
        limit, cap, hi, lo = self._limit, self._step_limit, MAX_COMMAND, -MAX_COMMAND

        def advance(v: float) -> tuple[float, bool, bool]:
            command(hi if v > hi else (lo if v < lo else v))  # clip_command, inlined
            iterate()
            it = self._iteration + 1
            self._iteration = it
            r = reading()
            out = not (-limit < r < limit)
            return r, out, (not out) and it >= cap

        return advance

    # --- dm_env ----------------------------------------------------------------------------
    def reset(self) -> dm_env.TimeStep:
        """Starts a new episode (dm_env contract)."""
        if not self.fast:
            self._iteration = 0
            return super().reset()
        r = self.reset_reading()
        return dm_env.TimeStep(dm_env.StepType.FIRST, None, None, self._observation(r))

    def _observation(self, r: float) -> collections.OrderedDict:
        """:meth:`Balance.get_observation` from the raw arrays, given the pitch reading."""
        obs = collections.OrderedDict()
        obs["pitch"] = np.array([r])
        obs["pitch_rate"] = np.array([self.pitch_rate()])
        obs["wheel_speed"] = self._wheels.copy()
        obs["orientation"] = self._quat.copy()
        return obs

    def step(self, action) -> dm_env.TimeStep:
        """Advances one iteration (dm_env contract); fast path unless ``fast=False``."""
        if not self.fast:
            ts = super().step(action)
            self._iteration = self._step_count
            if ts.last() and ts.discount == 1.0 and not self._task.in_limit(self._physics):
                # dm_control lets the step limit win; leaving the limit is a termination.
                ts = ts._replace(discount=0.0)
            return ts
        if self._reset_next_step:
            return self.reset()
        r, out, truncated = self.advance(wheel_command(action))
        self._step_count = self._iteration
        obs = self._observation(r)
        if out:
            self._reset_next_step = True
            return dm_env.TimeStep(dm_env.StepType.LAST, 0.0, 0.0, obs)
        if truncated:
            self._reset_next_step = True
            return dm_env.TimeStep(dm_env.StepType.LAST, 1.0, 1.0, obs)
        return dm_env.TimeStep(dm_env.StepType.MID, 1.0, 1.0, obs)

    @property
    def iteration(self) -> int:
        """Iterations taken in the current episode."""
        return self._iteration


def make_physics(scenario: Scenario) -> Physics:
    """Compiles the robot model for a scenario."""
    return Physics.from_xml_string(model.robot_xml(scenario.model_params))


def load(
    scenario: str | Scenario = "paper",
    seed: int | np.random.RandomState | None = None,
    fast: bool = True,
    **overrides,
) -> BalanceEnvironment:
    """Suite-style loader: the balance task for a scenario, overrides by field name.

    Args:
        scenario: a registered name (``paper``, ``original-code``, ``learnable``,
            ``upright-com``) or a
            :class:`~replication.scenarios.Scenario`.
        seed: seeds the task's ``random`` (the initial tilt), the only randomness.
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
