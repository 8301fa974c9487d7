"""The classical controllers of the authors' earlier paper, and a model-based LQR baseline.

The seed paper compares its learners with the PID, fuzzy-P and LQR controllers of the
authors' earlier paper (AIP Conf. Proc. 1980, 060005, 2018; "performance curves", Fig. 8).
Their code is public (``sezan92/self_balancing_robot``: ``src/SelfBalance.py`` with
``src/pidcontrol.py``, ``src/SelfBalance_withLQR.py``, and the fuzzy node in
``Notebook/Controllers.ipynb``); each controller here is that code's law, every gain a
field of a frozen config whose default is the authors' value. Each is a
:class:`replication.rollout.Policy`: ``reset()`` at episode start, ``__call__(e)`` returns
the wheel command v (m/s) for the current state of the environment ``e``.

What the authors' controllers read. All three subscribe to the IMU and read the chassis
quaternion's y component ``q_y`` (``sin(theta/2)`` for a pure pitch ``theta``): the PID
uses it raw, fuzzy and LQR as ``q_y * 180 / 3.1416`` -- note 3.1416 here, where the DQN
notebook (and ``original-code``'s pitch reading) uses 3.14. They read the IMU whatever a
scenario's ``pitch_reading`` is: that reading only decides when the episode ends.

Sign convention. In our frame positive pitch is the top leaning forward (+x) and a
positive command drives forward (+x). All three laws as coded command ``v`` with the
sign of ``q_y``: lean forward, drive forward -- the direction that brings the wheels
back under the centre of mass. No sign change was needed; each config still has a
``sign`` (default +1, as coded) so the opposite convention can be measured.

* :class:`PID` -- ``v = -(Kp E + Ki S + Kd dE)`` with ``E = 0 - q_y``, clipped to +-26.
* :class:`FuzzyP` -- scikit-fuzzy Mamdani P controller on ``q_y`` "degrees".
* :class:`AuthorsLQR` -- ``v = K [y, y - y_prev]`` with K from a continuous-time LQR of
  the authors' 2-state model.
* :class:`ModelLQR` -- the modern baseline: discrete LQR of the MuJoCo model itself,
  linearised at upright with ``mujoco.mjd_transitionFD``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import scipy.linalg
import skfuzzy as fuzz
from skfuzzy import control as ctrl

from replication.world import model

if TYPE_CHECKING:  # pragma: no cover
    from replication.env import BalanceEnvironment

#: The authors' degrees-per-radian in the controller nodes: ``180 / 3.1416``
#: (``SelfBalance_withLQR.py``, the fuzzy node of ``Controllers.ipynb``).
CONTROLLER_SCALE = 180.0 / 3.1416


def imu_quat_y(e: BalanceEnvironment) -> float:
    """The chassis quaternion's y component, as the authors' IMU callback read it."""
    return float(e.physics.orientation()[2])


# --- PID ------------------------------------------------------------------------------
@dataclass(frozen=True)
class PIDConfig:
    """Gains of the authors' PID (``src/SelfBalance.py`` and ``src/pidcontrol.py``)."""

    kp: float = 25.0
    """Proportional gain on the raw quaternion y (``Kp = 25``)."""
    ki: float = 0.8
    """Integral gain (``Ki = 0.8``)."""
    kd: float = 0.1
    """Derivative gain (``Kd = 0.1``)."""
    dt: float = 1.0
    """Time step of ``getCorrection`` (default ``dt=1``: per callback, not per second)."""
    setpoint: float = 0.0
    """Target quaternion y (``setPoint = 0``)."""
    clip: float = 26.0
    """``|v|`` is clipped to this, m/s (``if xvel > 26: xvel = 26``)."""
    sign: float = 1.0
    """+1: the command as coded (``xvel = -getCorrection(...)``); -1 flips it."""


class PID:
    """The authors' PID on the raw quaternion y, exactly as ``pidcontrol.py`` computes it.

    Per callback, with ``E = setpoint - q_y``::

        dE = (E - E_prev) / dt   except on the first call, where dE = 0
        S  = S + E * dt          except on the first call, where S stays 0
        v  = sign * clip(-(Kp E + Ki S + Kd dE), +-26)

    So the integral omits the first callback's error and the first call has no derivative
    (PyQuadSim's ``if self.t > 0``). No anti-windup: ``S`` keeps growing while ``v`` is
    clipped. One callback is one environment iteration.

    Sign: ``v = Kp q_y + ...``: positive ``q_y`` (leaning forward in our frame) drives
    forward, which is the restoring direction. Measured: as coded it balances 2000
    iterations in ``upright-com`` unless the initial tilt is large (about 0.9 deg): then
    its first command (0.2 m/s from rest) throws the robot off the floor; with ``sign=-1``
    it falls within about 60 iterations.
    """

    def __init__(self, config: PIDConfig = PIDConfig(), name: str = "PID"):
        """Args:
        config: the gains (defaults: the authors').
        name: label for tables and plots.
        """
        self.config = config
        self.name = name
        self.reset()

    def reset(self) -> None:
        """Clears the integral, the previous error and the call counter."""
        self._e_prev = 0.0
        self._sum = 0.0
        self._t = 0

    def command(self, q_y: float) -> float:
        """One callback for a raw quaternion-y reading: the clipped command, m/s."""
        c = self.config
        err = c.setpoint - q_y
        d_err = (err - self._e_prev) / c.dt if self._t > 0 else 0.0
        if self._t > 0:
            self._sum += err * c.dt
        correction = c.kp * err + c.ki * self._sum + c.kd * d_err
        self._t += 1
        self._e_prev = err
        v = min(max(-correction, -c.clip), c.clip)
        return c.sign * v

    def __call__(self, e: BalanceEnvironment) -> float:
        """The command for the environment's current IMU quaternion."""
        return self.command(imu_quat_y(e))


# --- fuzzy P --------------------------------------------------------------------------
@dataclass(frozen=True)
class FuzzyConfig:
    """The authors' fuzzy-P controller (fuzzy node of ``Notebook/Controllers.ipynb``).

    (``src/SelfBalance_withFuzzyP.py`` is a quadrotor variant of the same rules: it reads
    ``orientation.z`` and commands ``angular.z``; the notebook's node is the balancer.)

    Universes are ``np.arange(start, stop, step)`` as coded, so the input runs -3 ...
    3.9 and the output -50 ... 49 (``arange`` excludes ``stop``). The input gets 5
    automatic memberships (``automf(5)``: poor, mediocre, average, decent, good) evenly
    spread over that asymmetric universe: 'average' peaks at +0.45, not 0.
    """

    input_universe: tuple[float, float, float] = (-3.0, 4.0, 0.1)
    """Pitch "degrees" universe ``np.arange(-3, 4, 0.1)``."""
    output_universe: tuple[float, float, float] = (-50.0, 50.0, 1.0)
    """Velocity universe ``np.arange(-50, 50, 1)``, m/s."""
    output_terms: tuple[tuple[str, tuple[float, float, float]], ...] = (
        ("nl", (-50.0, -30.0, -15.0)),
        ("ns", (-30.0, -15.0, 0.0)),
        ("m", (-15.0, 0.0, 15.0)),
        ("ps", (0.0, 15.0, 30.0)),
        ("pl", (15.0, 30.0, 50.0)),
    )
    """Output triangles ``fuzz.trimf(velocity.universe, [a, b, c])``."""
    rules: tuple[tuple[str, str], ...] = (
        ("poor", "nl"),
        ("mediocre", "ns"),
        ("average", "m"),
        ("decent", "ps"),
        ("good", "pl"),
    )
    """``ctrl.Rule(yaw[input], velocity[output])``, one per pair."""
    defuzzify_method: str = "centroid"
    """scikit-fuzzy's default defuzzification, as coded."""
    scale: float = CONTROLLER_SCALE
    """Input = ``q_y * scale`` (``data.orientation.y * 180 / 3.1416``)."""
    setpoint: float = 0.0
    """``xvel1.input['yaw'] = y - setPoint`` with ``setPoint = 0``."""
    table_step: float = 0.005
    """Spacing of the precomputed lookup table over the input universe (ours)."""
    sign: float = 1.0
    """+1: the command as coded (``vel.linear.x = xvel``); -1 flips it."""


def fuzzy_simulation(config: FuzzyConfig = FuzzyConfig()):
    """The authors' scikit-fuzzy system as a fresh ``ControlSystemSimulation``.

    Inputs outside the universe are clipped to it (scikit-fuzzy's default
    ``clip_to_bounds=True``, which the authors' code relied on).
    """
    yaw = ctrl.Antecedent(np.arange(*config.input_universe), "yaw")
    velocity = ctrl.Consequent(
        np.arange(*config.output_universe), "velocity", defuzzify_method=config.defuzzify_method
    )
    yaw.automf(5)
    for label, abc in config.output_terms:
        velocity[label] = fuzz.trimf(velocity.universe, list(abc))
    rules = [ctrl.Rule(yaw[a], velocity[b]) for a, b in config.rules]
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules))


class FuzzyP:
    """The authors' fuzzy-P controller, evaluated through a precomputed lookup table.

    scikit-fuzzy's ``compute()`` costs 1-2 ms per call, so at construction the
    controller evaluates scikit-fuzzy once on an array of inputs spanning the input
    universe every ``table_step`` (which includes the universe's grid points and the
    membership peaks) and interpolates linearly at call time. ``tests/test_controllers.py``
    checks the table against scalar ``compute()`` calls.

    Law: ``v = sign * F(clip(q_y * 180/3.1416 - setpoint, universe))``; with the
    authors' asymmetric universe ``F(0) = -4.49`` m/s and ``F = 0`` at +0.45 (the
    'average' peak), i.e. at 0.9 deg true pitch. ``F`` rises from -31.7 to +31.6 m/s
    across the universe: positive readings (leaning forward) drive forward.
    """

    def __init__(self, config: FuzzyConfig = FuzzyConfig(), name: str = "fuzzy P"):
        """Builds the fuzzy system and its lookup table (under a second).

        Args:
            config: memberships, rules and scale (defaults: the authors').
            name: label for tables and plots.
        """
        self.config = config
        self.name = name
        universe = np.arange(*config.input_universe)
        self.input_min = float(universe.min())
        self.input_max = float(universe.max())
        n = int(round((self.input_max - self.input_min) / config.table_step)) + 1
        self.table_x = np.linspace(self.input_min, self.input_max, n)
        sim = fuzzy_simulation(config)
        sim.input["yaw"] = self.table_x
        sim.compute()
        self.table_v = np.asarray(sim.output["velocity"], dtype=np.float64).copy()

    def reset(self) -> None:
        """A P controller has no memory."""

    def output(self, reading: float) -> float:
        """Defuzzified velocity for a pitch "degrees" input (before ``sign``), m/s."""
        x = min(max(reading - self.config.setpoint, self.input_min), self.input_max)
        return float(np.interp(x, self.table_x, self.table_v))

    def __call__(self, e: BalanceEnvironment) -> float:
        """The command for the environment's current IMU quaternion."""
        return self.config.sign * self.output(imu_quat_y(e) * self.config.scale)


# --- the authors' LQR -----------------------------------------------------------------
@dataclass(frozen=True)
class AuthorsLQRConfig:
    """The authors' LQR (``src/SelfBalance_withLQR.py``).

    Model ``x' = A x + B u`` for the state [pitch "degrees", its rate], from the CTMS
    inverted-pendulum tutorial the authors cite; cost ``Q``, ``R``. K is the
    continuous-time LQR gain of python-control's ``lqr(A, B, Q, R)``.
    """

    a: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 1.0), (47.77, 0.0))
    """``A = [[0, 1], [47.77, 0]]``."""
    b: tuple[float, float] = (0.0, 10.52)
    """``B = [[0], [10.52]]``."""
    q: tuple[float, float] = (100.0, 1000.0)
    """Diagonal of ``Q = [[100, 0], [0, 1000]]``."""
    r: float = 1e-4
    """``R = 0.0001``."""
    scale: float = CONTROLLER_SCALE
    """State pitch = ``q_y * scale`` (``data.orientation.y * 180 / 3.1416``)."""
    clip: float | None = None
    """Optional ``|v|`` limit, m/s; the authors published ``K x`` unclipped (None)."""
    sign: float = 1.0
    """+1: ``v = +K x`` as coded; -1 gives the textbook ``u = -K x``."""


def authors_lqr_gain(config: AuthorsLQRConfig = AuthorsLQRConfig()) -> np.ndarray:
    """The continuous-time LQR gain ``K = R^-1 B^T P`` (shape (2,)), P from the CARE."""
    a = np.asarray(config.a, dtype=np.float64)
    b = np.asarray(config.b, dtype=np.float64).reshape(2, 1)
    q = np.diag(np.asarray(config.q, dtype=np.float64))
    r = np.array([[config.r]])
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p).reshape(2)


class AuthorsLQR:
    """The authors' LQR law: ``v = sign * K [y, y - y_prev]``, ``y = q_y * 180/3.1416``.

    As coded, the "rate" is the change of ``y`` since the previous callback (``y_prev``
    starts at 0, so the first call's rate is ``y`` itself) and the command is ``+K x``,
    not the LQR's ``u = -K x``: in the authors' model (``B > 0`` pushes the pitch up) that
    is destabilising, but physically it drives toward the lean, the restoring direction in
    our frame. With K = [1004.6, 3162.3] the command is about 1000 m/s per "degree"; the
    environment clips it to +-200 m/s.
    """

    def __init__(self, config: AuthorsLQRConfig = AuthorsLQRConfig(), name: str = "LQR (authors)"):
        """Args:
        config: model, weights, scale, clip (defaults: the authors').
        name: label for tables and plots.
        """
        self.config = config
        self.name = name
        self.gain = authors_lqr_gain(config)
        self.reset()

    def reset(self) -> None:
        """Forgets the previous pitch (the authors' ``self.y_ = 0``)."""
        self._y_prev = 0.0

    def command(self, y: float) -> float:
        """One callback for a pitch "degrees" reading ``y``: the command, m/s."""
        x0, x1 = y, y - self._y_prev
        self._y_prev = y
        v = self.config.sign * float(self.gain[0] * x0 + self.gain[1] * x1)
        clip = self.config.clip
        if clip is not None:
            v = min(max(v, -clip), clip)
        return v

    def __call__(self, e: BalanceEnvironment) -> float:
        """The command for the environment's current IMU quaternion."""
        return self.command(imu_quat_y(e) * self.config.scale)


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
