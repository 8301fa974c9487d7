"""The robot's physics, with numbers: URDF values, falls, readings, the servo, a balance.

The fall-time checks compare MuJoCo with two independent predictions: the model's own
linearisation (``mujoco.mjd_transitionFD``) and a rigid rolling pendulum built from the
URDF numbers alone (wheels locked to the chassis by the servo, rolling without slip).
"""

import math

import mujoco
import numpy as np
import pytest

from replication import env
from replication.world import model, scenarios

G = 9.81
#: The CoM over the axle (``upright-com``), as an explicit override so these checks do not
#: depend on which registered scenario carries it.
OVER_AXLE = {"com_x": model.COM_OVER_AXLE_X}


def _physics(params: model.ModelParams) -> env.Physics:
    return env.Physics.from_xml_string(model.robot_xml(params))


def _at_tilt(name: str, tilt_deg: float, **overrides) -> env.BalanceEnvironment:
    e = env.load(name, seed=0, **overrides)
    e.reset()
    with e.physics.reset_context():
        e.physics.set_pitch(tilt_deg)
    return e


def _fall_iterations(e: env.BalanceEnvironment, v: float = 0.0, cap: int = 5000) -> int:
    """Iterations at command ``v`` until the pitch leaves the limit (cap if it never does)."""
    for n in range(1, cap + 1):
        _, out, _ = e.advance(v)
        if out:
            return n
    return cap


def _true_limit_rad(sc: scenarios.Scenario) -> float:
    """The scenario's pitch limit as a true pitch angle, rad."""
    if sc.pitch_reading == "true":
        return math.radians(sc.pitch_limit)
    return 2.0 * math.asin(sc.pitch_limit * 3.14 / 180.0)


# --- the URDF's numbers ------------------------------------------------------------------


def test_total_mass_is_the_urdfs():
    m = env.load("paper").physics.model
    assert float(np.sum(m.body_mass)) == pytest.approx(0.388 + 2 * 0.0377, rel=1e-12)
    assert m.body("chassis").mass[0] == pytest.approx(0.388)
    assert m.body("left_wheel").mass[0] == pytest.approx(0.0377)
    assert m.body("right_wheel").mass[0] == pytest.approx(0.0377)


def test_wheels_are_the_urdfs_cylinders():
    m = env.load("paper").physics.model
    for name in ("left_wheel", "right_wheel"):
        geom = m.geom(name)
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
        assert geom.size[0] == pytest.approx(0.0316)  # radius
        assert 2 * geom.size[1] == pytest.approx(0.037)  # length (MuJoCo stores half)
        np.testing.assert_allclose(m.body(name).inertia, [9.6758e-5, 6.8429e-5, 9.6758e-5])
    # Wheel centres: the URDF joint origins, relative to the chassis (0.001 m above base).
    np.testing.assert_allclose(m.body("left_wheel").pos, [-0.0135, 0.0875, -0.0795])
    np.testing.assert_allclose(m.body("right_wheel").pos, [-0.016, -0.0875, -0.0795])


@pytest.mark.parametrize("name", scenarios.names())
def test_chassis_centre_of_mass_is_the_scenarios(name):
    sc = scenarios.get(name)
    m = env.load(name).physics.model
    np.testing.assert_allclose(m.body("chassis").ipos, [sc.com_x, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.body("chassis").inertia, [0.0113, 0.01094, 0.00971])
    np.testing.assert_allclose(m.geom("chassis").size, [0.0375, 0.0875, 0.0785])


def _robot_com_ahead_of_axle(m) -> float:
    chassis, wheels = m.body("chassis"), [m.body("left_wheel"), m.body("right_wheel")]
    total = chassis.mass[0] + sum(w.mass[0] for w in wheels)
    com_x = (chassis.mass[0] * chassis.ipos[0] + sum(w.mass[0] * w.pos[0] for w in wheels)) / total
    return com_x - 0.5 * (wheels[0].pos[0] + wheels[1].pos[0])


def test_centre_of_mass_relative_to_the_axle():
    # The URDF's CoM puts the whole robot's CoM 44 mm ahead of the axle.
    ahead = _robot_com_ahead_of_axle(env.load("paper").physics.model)
    assert ahead == pytest.approx((0.0375 + 0.01475) * 0.388 / 0.4634, abs=1e-6)
    assert ahead == pytest.approx(0.0437, abs=1e-4)
    # COM_OVER_AXLE_X puts it over the axle.
    assert _robot_com_ahead_of_axle(env.load("paper", **OVER_AXLE).physics.model) == (
        pytest.approx(0.0, abs=1e-12)
    )


# --- rest ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", scenarios.names())
@pytest.mark.parametrize("tilt", [0.0, 1.0, -1.0])
def test_robot_starts_at_rest_on_the_floor(name, tilt):
    """set_pitch puts the floor under the robot's weight: no bounce on the first step.

    (It used to sink the wheels 2.3 mm = g m / kp, which with MuJoCo's default solimp
    meant twice the robot's weight on the floor and a 2 mm hop.)
    """
    e = _at_tilt(name, tilt)
    m, d = e.physics.model.ptr, e.physics.data.ptr
    mujoco.mj_forward(m, d)
    force = np.zeros(6)
    normal = 0.0
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, force)
        normal += force[0]
    weight = float(np.sum(m.body_mass)) * G
    assert d.ncon == 4  # two wheels, each a line contact of two points
    tol = 1e-6 if tilt == 0.0 else 0.05
    assert normal == pytest.approx(weight, rel=tol)
    assert abs(d.qacc[2]) < 0.06 * G  # the chassis origin (the CoM's is 0 within tol)
    assert np.all(d.qvel == 0.0)
    height0 = d.qpos[2]
    for _ in range(20):
        e.advance(0.0)
    assert abs(d.qpos[2] - height0) < 1e-4  # a tenth of a millimetre, not a hop


# --- falls: measured vs the model's linearisation and a rolling pendulum ----------------


def _rolling_pendulum(com_x: float):
    """Rigid robot (wheels locked) rolling without slip: J(theta), dV/dtheta, sigma^2, c0.

    Composite CoM at (a, h) from the axle in the body frame; the wheel centre moves
    r * theta, so the CoM is at (r theta + a cos + h sin, r - a sin + h cos).
    """
    mch, mw, r = model.CHASSIS_MASS, model.WHEEL_MASS, model.WHEEL_RADIUS
    axle_x = 0.5 * (model.LEFT_WHEEL_POS[0] + model.RIGHT_WHEEL_POS[0])
    axle_z = model.LEFT_WHEEL_POS[2] - model.CHASSIS_ABOVE_FOOTPRINT
    a_ch, h_ch = com_x - axle_x, -axle_z
    mass = mch + 2 * mw
    a, h = mch * a_ch / mass, mch * h_ch / mass
    i_cm = (
        model.CHASSIS_INERTIA[1]
        + 2 * model.WHEEL_INERTIA[1]
        + mch * ((a_ch - a) ** 2 + (h_ch - h) ** 2)
        + 2 * mw * (a**2 + h**2)
    )

    def inertia(th):
        dx = r - a * math.sin(th) + h * math.cos(th)
        dz = -a * math.cos(th) - h * math.sin(th)
        return i_cm + mass * (dx * dx + dz * dz)

    def torque(th):  # -dV/dtheta
        return mass * G * (a * math.cos(th) + h * math.sin(th))

    j0 = inertia(0.0)
    return inertia, torque, mass * G * h / j0, mass * G * a / j0


def _rolling_fall_seconds(com_x: float, theta0: float, limit: float, dt: float = 1e-5) -> float:
    inertia, torque, _, _ = _rolling_pendulum(com_x)
    th, w, t = theta0, 0.0, 0.0
    while abs(th) < limit:
        dj = (inertia(th + 1e-6) - inertia(th - 1e-6)) / 2e-6
        w += (torque(th) - 0.5 * dj * w * w) / inertia(th) * dt
        th += w * dt
        t += dt
    return t


def _linearise(e: env.BalanceEnvironment):
    """(A, drift, sigma): mjd_transitionFD at the current state (ctrl 0, wheels servo-held),
    the one-step drift of that state in tangent space, and the unstable rate ln(max eig)/dt."""
    m, d = e.physics.model.ptr, e.physics.data.ptr
    mujoco.mj_forward(m, d)
    n = 2 * m.nv + m.na
    a = np.zeros((n, n))
    mujoco.mjd_transitionFD(m, d, 1e-6, 1, a, None, None, None)
    nxt = mujoco.MjData(m)
    nxt.qpos[:], nxt.qvel[:], nxt.ctrl[:] = d.qpos, d.qvel, d.ctrl
    mujoco.mj_step(m, nxt)
    dq = np.zeros(m.nv)
    mujoco.mj_differentiatePos(m, dq, 1.0, d.qpos, nxt.qpos)
    drift = np.concatenate([dq, nxt.qvel - d.qvel])
    sigma = math.log(np.max(np.linalg.eigvals(a).real)) / m.opt.timestep
    return a, drift, sigma


FALLS = [
    ("paper", {}, 0.0),
    ("paper", {}, 2.0),
    ("paper", {}, -2.0),
    ("paper", {"command_hold": 0.0}, 2.0),
    ("original-code", {}, 2.0),
    ("learnable", {}, 2.0),
    ("learnable", OVER_AXLE, 2.0),
    ("learnable", OVER_AXLE, -2.0),
]


@pytest.mark.parametrize("name, overrides, tilt", FALLS)
def test_zero_command_fall_time_matches_linearisation(name, overrides, tilt):
    """Zero command (servo holds the wheels): the robot leaves the limit, when predicted.

    Three predictions of the iteration at which |pitch| reaches the limit:

    1. Full linearisation: ``mjd_transitionFD`` at the initial state x0 gives A; with the
       one-step drift b = f(x0) - x0, iterate the affine model dx <- A dx + b and read the
       pitch (tangent index 4). Within 2 %.
    2. Pitch-only reduction: sigma = ln(max real eig A) / dt, and the pitch obeys
       theta'' = sigma^2 theta + c, i.e. theta(t) = (theta0 + c/sigma^2) cosh(sigma t)
       - c/sigma^2, with c the constant (theta = 0) term of the rolling pendulum,
       M g a / J0 (a = CoM ahead of the axle). Within 5 %.
       Not used: c = qacc[pitch] from ``mj_forward`` at x0. MuJoCo's soft contact lets the
       wheels creep for the first ~10 ms, so that acceleration (16.6 rad/s^2 upright in
       ``paper``) relaxes to the rolling value (11.7) and the estimate falls ~15 % short.
    3. The nonlinear rolling pendulum, integrated. Within 3 %.
    """
    e = _at_tilt(name, tilt, **overrides)
    sc = e.scenario
    limit = _true_limit_rad(sc)
    theta0 = math.radians(tilt)
    dt = sc.physics_dt
    a, drift, sigma = _linearise(e)

    x = np.zeros_like(drift)
    affine = 0
    while abs(theta0 + x[4]) < limit and affine < 5000:
        x = a @ x + drift
        affine += 1

    _, _, _, c0 = _rolling_pendulum(sc.com_x)
    k = c0 / sigma**2
    amp = theta0 + k
    cosh_t = math.acosh((math.copysign(limit, amp) + k) / amp) / sigma
    rolling_t = _rolling_fall_seconds(sc.com_x, theta0, limit)

    measured = _fall_iterations(e)
    assert measured < sc.max_iterations
    assert affine == pytest.approx(measured, rel=0.02, abs=1)
    assert cosh_t / dt == pytest.approx(measured, rel=0.05)
    assert rolling_t / dt == pytest.approx(measured, rel=0.03)


@pytest.mark.parametrize("overrides", [{}, OVER_AXLE])
def test_unstable_rate_is_the_rolling_pendulums(overrides):
    """sigma from mjd_transitionFD upright vs sqrt(M g h / J0) of the rolling pendulum."""
    e = _at_tilt("paper", 0.0, **overrides)
    _, _, sigma = _linearise(e)
    _, _, sigma2, _ = _rolling_pendulum(e.scenario.com_x)
    assert sigma == pytest.approx(math.sqrt(sigma2), rel=0.06)
    assert 4.0 < sigma < 4.6  # 1/s: about 0.23 s per e-fold


def test_zero_command_falls_from_upright_only_with_the_urdf_com():
    # URDF CoM: upright is not an equilibrium; over the axle it is.
    assert 100 < _fall_iterations(_at_tilt("paper", 0.0)) < 140
    e = _at_tilt("learnable", 0.0, **OVER_AXLE)
    assert _fall_iterations(e, cap=2000) == 2000
    assert abs(e.physics.pitch()) < 0.01


# --- pitch readings ----------------------------------------------------------------------


@pytest.mark.parametrize("theta", [-9.0, -5.0, -1.0, 0.25, 3.0, 7.5])
def test_quaternion_y_reading_is_the_authors(theta):
    physics = env.load("original-code").physics
    with physics.reset_context():
        physics.set_pitch(theta)
    assert physics.pitch_quat_y() == pytest.approx(
        math.sin(math.radians(theta) / 2) * 180 / 3.14, rel=1e-12
    )
    assert physics.pitch() == pytest.approx(theta, rel=1e-12, abs=1e-12)
    # The IMU sensor reports the same quaternion.
    np.testing.assert_allclose(
        physics.named.data.sensordata["imu_orientation"], physics.orientation(), atol=1e-12
    )


def test_readings_of_the_environment_use_the_scenarios_reading():
    for name, expected in (
        ("paper", lambda th: th),
        ("original-code", lambda th: math.sin(math.radians(th) / 2) * 180 / 3.14),
    ):
        e = _at_tilt(name, 4.0)
        assert e.reading() == pytest.approx(expected(4.0), rel=1e-12)
    # The code's limit in true pitch is 9.75 degrees.
    e = _at_tilt("original-code", 9.70)
    assert not e.advance(0.0)[1]
    e = _at_tilt("original-code", 9.80)
    assert e.advance(0.0)[1]


# --- the wheel servo -----------------------------------------------------------------------


def _servo_run(kv: float, integrator: str, v: float, steps: int):
    """Wheel-speed error (rad/s) and |torque| per step after a step to ``v`` m/s, robot on
    the floor with its CoM over the axle."""
    ph = _physics(
        model.ModelParams(servo_gain=kv, integrator=integrator, com_x=model.COM_OVER_AXLE_X)
    )
    with ph.reset_context():
        ph.set_pitch(0.0)
    m, d = ph.model.ptr, ph.data.ptr
    target = v / model.WHEEL_RADIUS
    d.ctrl[:] = target
    err, torque = np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        mujoco.mj_step(m, d)
        err[k] = ph.wheel_speeds()[0] - target
        torque[k] = abs(d.actuator_force[0])
    return err, torque, target


def test_servo_stability_limit_is_two_inertia_over_dt():
    assert model.servo_stability_limit() == pytest.approx(2 * 6.8429e-5 / 0.001)


@pytest.mark.parametrize("factor", [0.5, 0.9])
def test_euler_servo_tracks_below_the_explicit_limit(factor):
    err, _, target = _servo_run(factor * model.servo_stability_limit(), "Euler", 0.1, 40)
    assert np.max(np.abs(err[-10:])) < 0.01 * target


@pytest.mark.parametrize("factor", [2.0, 3.0])
def test_euler_servo_chatters_above_twice_the_explicit_limit(factor):
    err, torque, target = _servo_run(factor * model.servo_stability_limit(), "Euler", 0.1, 40)
    assert np.max(np.abs(err[-10:])) > target  # error larger than the target itself
    assert np.all(torque[-10:] >= model.WHEEL_TORQUE_LIMIT - 1e-9)  # bang-bang at the limit
    assert np.sum(np.diff(np.sign(err[-20:])) != 0) >= 10  # flips sign nearly every step


def test_default_servo_tracks_a_small_step_within_ten_physics_steps():
    """kv = 0.1: a 0.1 m/s step is within 5 % after 6 ms and 1 % after 10 ms (measured)."""
    err, torque, target = _servo_run(model.DEFAULT_SERVO_GAIN, "implicitfast", 0.1, 40)
    assert abs(err[3]) > 0.2 * target  # a first-order lag, not Gazebo's one-step motor
    assert np.max(np.abs(err[6:])) < 0.05 * target
    assert np.max(np.abs(err[10:])) < 0.01 * target
    assert np.max(torque) < model.WHEEL_TORQUE_LIMIT  # never saturated


@pytest.mark.parametrize("kv", [0.5, 1.0, 3.0])
def test_implicit_servo_tracks_far_above_the_explicit_limit(kv):
    err, _, target = _servo_run(kv, "implicitfast", 0.1, 40)
    assert np.max(np.abs(err[-10:])) < 0.05 * target


def test_saturated_servo_is_integrated_explicitly():
    """A clamped actuator gets no implicit damping: above ~0.2 a saturating step chatters.

    kv = 10 on a 0.1 m/s step, and kv = 1 on a 10 m/s step (a paper action), saturate
    at +-10 N m and then flip every step; kv = 0.1 saturates for 3 steps and settles.
    """
    err, torque, target = _servo_run(10.0, "implicitfast", 0.1, 40)
    assert np.max(np.abs(err[-10:])) > target
    err, torque, _ = _servo_run(1.0, "implicitfast", 10.0, 300)
    assert np.sqrt(np.mean(err[-100:] ** 2)) > 30.0  # rad/s; target 316
    assert np.mean(torque[-100:] >= model.WHEEL_TORQUE_LIMIT - 1e-9) > 0.9
    err, torque, _ = _servo_run(0.1, "implicitfast", 10.0, 300)
    assert np.sqrt(np.mean(err[-100:] ** 2)) < 3.0
    assert np.all(torque[-100:] < model.WHEEL_TORQUE_LIMIT)


def test_default_servo_settles_after_a_paper_action():
    """The default gain (below the explicit bound) settles after a 10 m/s step."""
    err, _, _ = _servo_run(model.DEFAULT_SERVO_GAIN, "implicitfast", 10.0, 300)
    assert np.sqrt(np.mean(err[-100:] ** 2)) < 3.0


# --- balancing and the accessors ---------------------------------------------------------


def _p_control(e: env.BalanceEnvironment, gain: float = 3.0) -> np.ndarray:
    """Runs v = gain * pitch until the episode ends; returns the pitch readings."""
    r = e.reset_reading()
    pitches = [r]
    for _ in range(e.scenario.max_iterations):
        r, out, truncated = e.advance(gain * r)
        pitches.append(r)
        if out or truncated:
            break
    assert not out, f"left the limit at iteration {e.iteration}"
    assert truncated and e.iteration == e.scenario.max_iterations
    return np.array(pitches)


@pytest.mark.parametrize("seed", range(5))
def test_p_controller_holds_learnable_for_2000_iterations(seed):
    """``learnable`` (URDF CoM, no command hold): v = 3 * pitch stays inside the limit by
    leaning forward and accelerating (the CoM is 44 mm ahead of the axle). The lean grows
    by ~0.7 degrees per 0.5 s as the wheels slip more; at seed 0 it leaves at 3825."""
    e = env.load("learnable", seed=seed)
    pitches = _p_control(e)
    assert np.max(np.abs(pitches)) < 4.0
    assert 1.5 < pitches[-1] < 3.0  # leaning forward, still well inside 5 degrees
    assert e.physics.base_speed() > 5.0  # m/s after 2 s: it sprints, it does not balance


@pytest.mark.parametrize("seed", range(5))
def test_p_controller_balances_the_upright_com_robot(seed):
    e = env.load("learnable", seed=seed, **OVER_AXLE)
    pitches = _p_control(e)
    assert np.max(np.abs(pitches)) < 3.5  # one overshoot to about 2.8 degrees
    assert np.max(np.abs(pitches[-500:])) < 0.2  # then it settles near upright
    assert abs(e.physics.base_speed()) < 0.2


def test_p_controller_cannot_hold_the_paper_robot():
    # The URDF's CoM 44 mm ahead of the axle and the 0.1 s command hold: it falls.
    e = env.load("paper", seed=0)
    r = e.reset_reading()
    out = False
    while not out and e.iteration < 2000:
        r, out, _ = e.advance(3.0 * r)
    assert out and e.iteration < 500


def test_rolling_accessors_at_a_constant_slow_command():
    """At 0.05 m/s the wheels reach their target and roll without slip; base speed is the
    chassis origin's speed (finite-differenced from its position)."""
    e = _at_tilt("learnable", 0.0, **OVER_AXLE)
    ph = e.physics
    for _ in range(200):
        e.advance(0.05)
    np.testing.assert_allclose(ph.command(), [0.05, 0.05])
    # kv = 0.1 leaves a 0.4 % steady-state error (the torque rolling needs is kv * err).
    np.testing.assert_allclose(ph.wheel_speeds(), ph.data.ctrl, rtol=5e-3)
    assert np.max(np.abs(ph.wheel_slip())) < 1e-3
    rim = (ph.wheel_speeds() + ph.data.qvel[4]) * model.WHEEL_RADIUS
    np.testing.assert_allclose(ph.axle_speeds(), rim, atol=1e-3)
    x0 = ph.named.data.qpos["root"][:3].copy()
    speed = ph.base_speed()
    e.advance(0.05)
    x1 = ph.named.data.qpos["root"][:3]
    assert (x1[0] - x0[0]) / e.scenario.physics_dt == pytest.approx(speed, rel=0.02)
    assert speed != pytest.approx(ph.axle_speeds()[0], rel=0.1)  # the origin is 8 cm up


def test_wheel_slip_is_zero_while_falling_with_locked_wheels():
    e = _at_tilt("learnable", 2.0, **OVER_AXLE)
    ph = e.physics
    for _ in range(350):
        e.advance(0.0)
    assert abs(ph.pitch_rate()) > 15.0  # deg/s: the chassis is rotating fast
    assert ph.base_speed() > 0.03
    assert np.max(np.abs(ph.wheel_slip())) < 0.02 * ph.base_speed()


def test_large_command_slips_the_wheels():
    # A paper action (+10 m/s) from rest: the rim spins far faster than the robot moves.
    e = _at_tilt("learnable", 0.0, **OVER_AXLE)
    for _ in range(5):
        e.advance(10.0)
    assert np.min(e.physics.wheel_slip()) > 1.0
