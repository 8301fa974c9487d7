"""The classical controllers and the rollout: hand-worked numbers, reference solvers, balance."""

import math

import control
import numpy as np
import pandas as pd
import pytest

from replication import env
from replication import rollout as ro
from replication.controllers import (
    CONTROLLER_SCALE,
    PID,
    AuthorsLQR,
    AuthorsLQRConfig,
    FuzzyP,
    PIDConfig,
    fuzzy_simulation,
    imu_quat_y,
)
from replication.model_lqr import ModelLQR


@pytest.fixture(scope="module")
def fuzzy() -> FuzzyP:
    return FuzzyP()


@pytest.fixture(scope="module")
def learnable_lqr() -> ModelLQR:
    return ModelLQR(env.load("upright-com", seed=0))


# --- PID ------------------------------------------------------------------------------
def test_pid_hand_worked_sequence():
    pid = PID()
    # call 1: E = -0.01; no derivative, no integral on the first call: v = 25 * 0.01
    assert pid.command(0.01) == pytest.approx(0.25, abs=1e-12)
    # call 2: E = -0.03, dE = -0.02, S = -0.03: v = 0.75 + 0.8*0.03 + 0.1*0.02
    assert pid.command(0.03) == pytest.approx(0.776, abs=1e-12)
    # call 3: E = +0.02, dE = +0.05, S = -0.01: v = -(0.5 - 0.008 + 0.005)
    assert pid.command(-0.02) == pytest.approx(-0.497, abs=1e-12)


def test_pid_clips_at_26_and_keeps_integrating():
    pid = PID()
    assert pid.command(1.0) == pytest.approx(25.0)
    assert pid.command(1.0) == pytest.approx(25.8)
    assert pid.command(1.0) == 26.0  # unclipped 26.6
    assert pid.command(1.0) == 26.0  # 27.4: no anti-windup
    neg = PID()
    assert [neg.command(-1.0) for _ in range(3)][-1] == -26.0


def test_pid_reset_and_sign_option():
    pid = PID()
    pid.command(0.5)
    pid.command(0.5)
    pid.reset()
    assert pid.command(0.01) == pytest.approx(0.25)
    assert PID(PIDConfig(sign=-1.0)).command(0.01) == pytest.approx(-0.25)


def test_pid_reads_the_raw_quaternion_y():
    e = env.load("upright-com", seed=0)
    e.reset_reading()
    e.physics.set_pitch(2.0)
    q_y = math.sin(math.radians(2.0) / 2)
    assert imu_quat_y(e) == pytest.approx(q_y, abs=1e-12)
    assert PID()(e) == pytest.approx(25 * q_y, abs=1e-12)


# --- fuzzy P --------------------------------------------------------------------------
def test_fuzzy_table_matches_skfuzzy_compute(fuzzy):
    sim = fuzzy_simulation()
    points = [-3.0, -2.345, -1.275, -0.5, 0.0, 0.1234, 0.45, 1.0, 2.175, 3.21, 3.9]
    for x in points:
        sim.input["yaw"] = x
        sim.compute()
        assert fuzzy.output(x) == pytest.approx(sim.output["velocity"], abs=1e-3), x


def test_fuzzy_hand_checked_points(fuzzy):
    # automf(5) on np.arange(-3, 4, 0.1) (-3 ... 3.9) puts 'average' at -3 + 6.9/2 = 0.45:
    # there only 'average' fires, and the centroid of the symmetric 'm' is 0.
    assert fuzzy.output(0.45) == pytest.approx(0.0, abs=1e-9)
    # At -3 only 'poor' fires: centroid of the triangle nl [-50, -30, -15] is -95/3.
    assert fuzzy.output(-3.0) == pytest.approx(-95.0 / 3.0, abs=1e-6)
    # Inputs outside the universe are clipped to it.
    assert fuzzy.output(-10.0) == fuzzy.output(-3.0)
    assert fuzzy.output(10.0) == fuzzy.output(fuzzy.input_max)
    # The asymmetric universe commands about -4.49 m/s at exactly upright.
    assert fuzzy.output(0.0) == pytest.approx(-4.4939, abs=1e-3)
    assert np.all(np.diff(fuzzy.table_v) >= -1e-9)  # monotone: lean forward, drive forward


def test_fuzzy_reads_quaternion_y_degrees(fuzzy):
    e = env.load("upright-com", seed=0)
    e.reset_reading()
    e.physics.set_pitch(1.5)
    y = math.sin(math.radians(1.5) / 2) * 180 / 3.1416
    assert imu_quat_y(e) * CONTROLLER_SCALE == pytest.approx(y, abs=1e-12)
    assert fuzzy(e) == pytest.approx(fuzzy.output(y), abs=1e-12)


# --- the authors' LQR -----------------------------------------------------------------
def test_authors_lqr_gain_equals_python_control():
    lqr = AuthorsLQR()
    cfg = lqr.config
    k_ref, _, _ = control.lqr(np.array(cfg.a), np.array(cfg.b).reshape(2, 1), np.diag(cfg.q), cfg.r)
    np.testing.assert_allclose(lqr.gain, np.asarray(k_ref).reshape(2), rtol=1e-6)
    np.testing.assert_allclose(lqr.gain, [1004.55, 3162.31], rtol=1e-5)


def test_authors_lqr_law_as_coded():
    lqr = AuthorsLQR()
    k0, k1 = lqr.gain
    assert lqr.command(0.2) == pytest.approx((k0 + k1) * 0.2)  # y_prev starts at 0
    assert lqr.command(0.3) == pytest.approx(k0 * 0.3 + k1 * 0.1)
    lqr.reset()
    assert lqr.command(0.2) == pytest.approx((k0 + k1) * 0.2)
    clipped = AuthorsLQR(AuthorsLQRConfig(clip=26.0))
    assert clipped.command(-0.2) == -26.0


# --- the model LQR --------------------------------------------------------------------
def test_model_lqr_closed_loop_is_stable(learnable_lqr):
    assert learnable_lqr.spectral_radius < 1.0
    mags = np.abs(np.linalg.eigvals(learnable_lqr.full_closed_loop))
    # On the full linearisation only the invariances (x, y, yaw, wheel difference) stay at 1.
    assert mags.max() < 1.0 + 1e-6
    assert int(np.sum(mags > 0.9995)) == 4


def test_model_lqr_leaves_the_environment_alone():
    e = env.load("upright-com", seed=1)
    e.reset_reading()
    before = e.physics.data.qpos.copy()
    ModelLQR(e)
    np.testing.assert_array_equal(e.physics.data.qpos, before)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_model_lqr_balances_upright_com(learnable_lqr, seed):
    e = env.load("upright-com", seed=seed)
    table = ro.rollout(e, learnable_lqr)
    assert len(table) == 2000
    assert table.reward.sum() == 2000
    assert bool(table.truncated.iloc[-1]) and not table.terminated.any()


def test_all_controllers_have_the_policy_shape(fuzzy, learnable_lqr):
    for p in (PID(), fuzzy, AuthorsLQR(), learnable_lqr, ro.ConstantPolicy()):
        assert isinstance(p, ro.Policy)
        assert isinstance(p.name, str) and p.name


# --- rollout --------------------------------------------------------------------------
def test_rollout_table_columns_lengths_and_reward():
    e = env.load("upright-com", seed=3)
    table = ro.rollout(e, ro.ConstantPolicy(0.0))  # falls before the cap
    assert tuple(table.columns) == ro.COLUMNS
    n = len(table)
    assert 1 < n < e.scenario.max_iterations
    assert table.iteration.tolist() == list(range(1, n + 1))
    np.testing.assert_allclose(table.time_s, table.iteration * e.scenario.iteration_seconds)
    inside = (table.pitch_reading.abs() < e.scenario.pitch_limit).sum()
    assert table.reward.sum() == inside == n - 1
    assert table.terminated.tolist() == [False] * (n - 1) + [True]
    assert not table.truncated.any()
    assert (table.command_m_s == 0.0).all()


def test_rollout_cap_truncates():
    e = env.load("upright-com", seed=0)
    table = ro.rollout(e, PID(), iterations=50)
    assert len(table) == 50
    assert table.truncated.tolist() == [False] * 49 + [True]
    assert table.reward.sum() == 50


def test_rollout_same_seed_same_table():
    a = ro.rollout(env.load("upright-com", seed=7), PID(), iterations=300)
    b = ro.rollout(env.load("upright-com", seed=7), PID(), iterations=300)
    pd.testing.assert_frame_equal(a, b)
    e = env.load("upright-com")
    c = ro.rollout(e, PID(), iterations=300, seed=7)
    ro.rollout(e, PID(), iterations=10, seed=123)
    d = ro.rollout(e, PID(), iterations=300, seed=7)
    pd.testing.assert_frame_equal(a, c)
    pd.testing.assert_frame_equal(c, d)
    other = ro.rollout(env.load("upright-com", seed=8), PID(), iterations=300)
    assert a.attrs["initial_reading"] != other.attrs["initial_reading"]


class _TwoActions:
    name = "two actions"

    def reset(self) -> None:
        pass

    def q_values(self, e) -> np.ndarray:
        r = e.reading()
        return np.array([-r, r])

    def __call__(self, e) -> float:
        return [-0.01, 0.01][int(np.argmax(self.q_values(e)))]


def test_rollout_logs_q_values_and_calls_on_step():
    e = env.load("upright-com", seed=0)
    rows = []
    table = ro.rollout(e, _TwoActions(), iterations=20, on_step=lambda e, row: rows.append(row))
    assert "q_values" in table.columns
    assert len(rows) == len(table) == 20
    assert all(q.shape == (2,) for q in table.q_values)
    first = table.q_values.iloc[0]
    assert first[1] == pytest.approx(table.attrs["initial_reading"])
    assert rows[-1]["iteration"] == 20 and "q_values" in rows[-1]


def test_fig8s_controller_set_is_the_authors_three_and_the_model_lqr():
    from replication.paper import experiments

    e = env.load("learnable", seed=0)
    kinds = [type(p) for p in experiments.controller_policies(e)]
    assert kinds[:3] == [PID, FuzzyP, AuthorsLQR] and kinds[3] is ModelLQR and len(kinds) == 4
    assert len(experiments.controller_policies(e, with_model_lqr=False)) == 3
