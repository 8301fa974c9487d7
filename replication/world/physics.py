"""The balance robot's physics: a dm_control ``Physics`` of named accessors.

Reads like a dm_control suite domain's physics (``suite/cartpole.py``): one-line,
docstringed accessors that read by name (``self.named.data.qpos['root']``), the robot
placed at rest at a tilt, and a reset context. Its :meth:`Physics.step` is one iteration
of the environment's world (:func:`replication.world.loops.iteration_steps`), so
dm_control's own ``Environment.step`` simulates what the fast path does.
"""

from __future__ import annotations

import contextlib
import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco

from replication.world import loops, model

if TYPE_CHECKING:  # pragma: no cover
    from replication.world.state import WorldState

_DISABLE_ACTUATION = int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)


def quat_y_reading(y: float) -> float:
    """The authors' pitch "degrees": ``imu.orientation.y * 180 / 3.14``."""
    return y * loops.QUAT_Y_SCALE


class Physics(dm_mujoco.Physics):
    """Physics of the balance robot, with named accessors (all read by name).

    ``state`` is the environment's :class:`~replication.world.state.WorldState` (set by
    the environment): :meth:`step` runs one iteration of its world and
    :meth:`reset_context` lets it keep what a reset does not erase.
    """

    state: WorldState | None = None

    def step(self, nstep: int = 1) -> None:
        """One iteration of the environment's world: ``control_period`` physics steps, or in
        the Gazebo world the iteration's drawn number, each with the plugins' work
        (``nstep``, dm_control's fixed sub-step count, is the scenario's and not used)."""
        self.state.iteration_steps()

    def orientation(self) -> np.ndarray:
        """Chassis orientation quaternion (w, x, y, z), as the IMU reports it."""
        return self.named.data.qpos["root"][3:7].copy()

    def pitch(self) -> float:
        """True chassis pitch, degrees (positive: top leans forward, +x)."""
        return loops.pitch_deg(*self.named.data.qpos["root"][3:7].tolist())

    def pitch_quat_y(self) -> float:
        """Pitch as the authors' code read it: quaternion y * 180 / 3.14."""
        return quat_y_reading(float(self.named.data.qpos["root"][5]))

    def pitch_reading(self, reading: str) -> float:
        """Pitch in the scenario's reading: ``true`` or ``quat_y``."""
        return self.pitch() if reading == "true" else self.pitch_quat_y()

    def pitch_rate(self) -> float:
        """Chassis angular velocity about its own y axis, degrees/s (the gyro's y)."""
        return float(self.named.data.qvel["root"][4]) * loops.RAD2DEG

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
        was stepped."""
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
        if self.state is not None:
            self.state.before_reset()
        mujoco.mj_resetData(self.model.ptr, self.data.ptr)
        if self.state is not None:
            self.state.after_data_reset()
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


def make_physics(scenario) -> Physics:
    """Compiles the robot model for a scenario."""
    return Physics.from_xml_string(model.robot_xml(scenario.model_params))
