"""A model-based LQR baseline: the discrete LQR of the MuJoCo model itself, linearised at
upright with ``mujoco.mjd_transitionFD``, with the cost weights named as constants (as
MuJoCo's ``LQR.ipynb`` does), in the controllers' call shape
(:class:`replication.rollout.Policy`). It is beside the authors' controllers
(:mod:`replication.controllers`), not theirs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import scipy.linalg

from replication.world import model

if TYPE_CHECKING:  # pragma: no cover
    from replication.env import BalanceEnvironment


# --- the model-based LQR baseline -----------------------------------------------------
#: The planar state the model LQR feeds back, in this order (units: rad, rad, rad/s,
#: rad/s, m/s, m, m/s). The free joint's x, y and yaw are left out: they are invariances
#: (marginal, uncontrollable modes that make the Riccati equation unsolvable); x with the
#: wheel angle would add another (their difference, the slip displacement). Roll and the
#: wheels' difference are decoupled by
#: symmetry. Base speed stays in (without it a wheel speed would read as slip), and so do
#: the height and its rate: with the URDF's centre of mass the pitch mode couples to the
#: contact's vertical mode, and a model without them misses the instability.
MODEL_LQR_STATES: tuple[str, ...] = (
    "pitch",  # chassis pitch, rad (tangent-space rotation about body y)
    "wheel_angle",  # mean wheel joint angle, rad (0 at reset)
    "pitch_rate",  # chassis angular velocity about body y, rad/s
    "wheel_speed",  # mean wheel joint speed relative to the chassis, rad/s
    "base_speed",  # forward speed of the chassis origin, m/s
    "height",  # chassis origin height above its rest height, m
    "height_rate",  # its rate, m/s
)

# Cost weights per iteration, in the units above; input = wheel-speed target, rad/s.
# Pitch dominates; the wheel angle is weighted lightly so the robot returns to where it
# started without trading pitch for position; the contact's vertical mode is stable and
# left free (0). The small R lets the wheels move but keeps the commands within the
# servo's linear range (|target - speed| < 100 rad/s at 10 N m and kv 0.1).
Q_PITCH = 1.0
Q_WHEEL_ANGLE = 1e-4
Q_PITCH_RATE = 1e-2
Q_WHEEL_SPEED = 1e-5
Q_BASE_SPEED = 1e-2
Q_HEIGHT = 0.0
Q_HEIGHT_RATE = 0.0
R_WHEEL_SPEED_TARGET = 1e-5


@dataclass(frozen=True)
class ModelLQRConfig:
    """Weights and linearisation settings of :class:`ModelLQR` (ours, not the authors')."""

    q: tuple[float, ...] = (
        Q_PITCH,
        Q_WHEEL_ANGLE,
        Q_PITCH_RATE,
        Q_WHEEL_SPEED,
        Q_BASE_SPEED,
        Q_HEIGHT,
        Q_HEIGHT_RATE,
    )
    """Diagonal state weights, in :data:`MODEL_LQR_STATES` order."""
    r: float = R_WHEEL_SPEED_TARGET
    """Weight on the common wheel-speed target (rad/s)."""
    fd_eps: float = 1e-6
    """Finite-difference step of ``mjd_transitionFD``."""
    fd_centered: bool = True
    """Centred differences."""
    clip: float | None = None
    """Optional ``|v|`` limit, m/s (default none)."""


def _full_to_reduced(nv: int, wheel_dofs: tuple[int, int], root_dof: int) -> np.ndarray:
    """Rows map the tangent state (dq, qvel) of size 2 nv to :data:`MODEL_LQR_STATES`."""
    p = np.zeros((len(MODEL_LQR_STATES), 2 * nv))
    left, right = wheel_dofs
    p[0, root_dof + 4] = 1.0  # rotation about body y
    p[1, left] = p[1, right] = 0.5
    p[2, nv + root_dof + 4] = 1.0
    p[3, nv + left] = p[3, nv + right] = 0.5
    p[4, nv + root_dof + 0] = 1.0  # world x velocity (= forward at zero yaw)
    p[5, root_dof + 2] = 1.0  # world z
    p[6, nv + root_dof + 2] = 1.0
    return p


class ModelLQR:
    """Discrete LQR of the MuJoCo model, linearised at upright; input = wheel-speed target.

    Construction (the environment's own state is not touched):

    1. a copy of the physics is put upright at rest, wheels on the floor
       (``set_pitch(0)``), and ``mj_forward`` is run;
    2. ``mujoco.mjd_transitionFD`` (centred differences) gives the one-physics-step
       Jacobians; with the command held for the scenario's ``control_period`` = n steps
       the iteration map is ``A^n`` and ``(A^(n-1) + ... + A + I) B``;
    3. both actuators get the same target ``u`` (rad/s): ``B`` is summed over them;
    4. the map is reduced to :data:`MODEL_LQR_STATES` (``P A P^+``, ``P B``; the left-out
       coordinates are taken at their rest values);
    5. ``scipy.linalg.solve_discrete_are`` gives ``K``; the law is ``u = -K x`` and the
       command ``v = u * wheel radius``.

    ``spectral_radius`` is that of the reduced closed loop; ``full_closed_loop`` is the
    gain applied to the full linearisation (``A - B K P``), whose only eigenvalues on the
    unit circle should be the four invariances (x, y, yaw, the wheels' difference).

    In ``upright-com`` (centre of mass over the axle) upright at rest is an equilibrium.
    With the URDF's centre of mass (``paper``, ``original-code``) it is not -- gravity
    pitches the robot forward at upright and the only rest equilibrium leans back 33 deg.
    The design is the same there (linearised at upright at rest; the constant gravity
    torque is left to the feedback as an unmodelled disturbance): the linear closed loop
    is stable, but its fixed point is the leaning-back one, outside the pitch limit, and
    holding upright would need a steady forward acceleration that no fixed-gain state
    feedback about rest produces. The scenario's ``command_hold`` is not modelled.
    """

    def __init__(
        self,
        e: BalanceEnvironment,
        config: ModelLQRConfig = ModelLQRConfig(),
        name: str = "LQR (model)",
    ):
        """Linearises the environment's model and solves the Riccati equation.

        Args:
            e: the environment whose model (and ``control_period``) the design uses.
            config: cost weights and finite-difference settings.
            name: label for tables and plots.
        """
        self.config = config
        self.name = name
        phys = e.physics.copy(share_model=True)
        m = phys.model.ptr
        with phys.reset_context():
            phys.set_pitch(0.0)
        d = phys.data.ptr
        mujoco.mj_forward(m, d)
        left, right = m.joint("left_wheel"), m.joint("right_wheel")
        root = m.joint("root")
        self._root_dof = int(root.dofadr[0])
        self._root_qpos = int(root.qposadr[0])
        self._wheel_dofs = (int(left.dofadr[0]), int(right.dofadr[0]))
        self._wheel_qpos = (int(left.qposadr[0]), int(right.qposadr[0]))
        self.rest_height = float(d.qpos[self._root_qpos + 2])

        nv = m.nv
        a1 = np.zeros((2 * nv, 2 * nv))
        b1 = np.zeros((2 * nv, m.nu))
        mujoco.mjd_transitionFD(m, d, config.fd_eps, config.fd_centered, a1, b1, None, None)
        b1 = b1 @ np.ones((m.nu, 1))  # one common target for both wheels
        n = e.scenario.control_period
        a_n = np.linalg.matrix_power(a1, n)
        b_n = sum(np.linalg.matrix_power(a1, i) for i in range(n)) @ b1

        p = _full_to_reduced(nv, self._wheel_dofs, self._root_dof)
        self.a = p @ a_n @ np.linalg.pinv(p)
        self.b = p @ b_n
        q = np.diag(np.asarray(config.q, dtype=np.float64))
        r = np.array([[config.r]])
        s = scipy.linalg.solve_discrete_are(self.a, self.b, q, r)
        self.gain = np.linalg.solve(r + self.b.T @ s @ self.b, self.b.T @ s @ self.a).reshape(-1)
        self.closed_loop = self.a - self.b @ self.gain[None, :]
        self.full_closed_loop = a_n - b_n @ self.gain[None, :] @ p

    @property
    def spectral_radius(self) -> float:
        """Largest eigenvalue modulus of the reduced closed loop ``A - B K`` (< 1: stable)."""
        return float(np.max(np.abs(np.linalg.eigvals(self.closed_loop))))

    def reset(self) -> None:
        """Full-state feedback has no memory."""

    def state(self, e: BalanceEnvironment) -> np.ndarray:
        """The reduced state :data:`MODEL_LQR_STATES` of the environment, now."""
        data = e.physics.data
        qpos, qvel = data.qpos, data.qvel
        lq, rq = self._wheel_qpos
        ld, rd = self._wheel_dofs
        dof = self._root_dof
        return np.array(
            [
                math.radians(e.physics.pitch()),
                0.5 * (qpos[lq] + qpos[rq]),
                qvel[dof + 4],
                0.5 * (qvel[ld] + qvel[rd]),
                e.physics.base_speed(),
                qpos[self._root_qpos + 2] - self.rest_height,
                qvel[dof + 2],
            ]
        )

    def __call__(self, e: BalanceEnvironment) -> float:
        """``v = -K x * wheel radius`` for the environment's current state, m/s."""
        v = -float(self.gain @ self.state(e)) * model.WHEEL_RADIUS
        clip = self.config.clip
        if clip is not None:
            v = min(max(v, -clip), clip)
        return v
