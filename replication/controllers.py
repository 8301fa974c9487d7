"""The classical controllers of the authors' earlier paper.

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
The modern baseline beside them, a discrete LQR of the MuJoCo model itself, is
:class:`replication.model_lqr.ModelLQR`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
import skfuzzy as fuzz
from skfuzzy import control as ctrl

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
