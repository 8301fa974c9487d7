"""The balance task as a dm_env environment (after dm_control's ``suite/suite_test.py``).

Every scenario, on both stepping paths (``fast=True``, and dm_control's own
``Environment.step`` with ``fast=False``), is run through dm_env's
``EnvironmentTestMixin``; then flat checks: names, specs, finiteness, rewards,
determinism, fast = dm_control bit for bit, truncation, termination, bad actions.
"""

import unittest

import dm_env
import mujoco
import numpy as np
import pytest
from dm_env import test_utils

from replication import env
from replication.world import model, scenarios

ALL = scenarios.names()
PATHS = (True, False)


def _push(name: str) -> int:
    """Iterations of one full command that surely leave the limit: 9-13 in a free world;
    in the velocity-reset world the pitch moves one step's quantum at a time (about 115
    iterations from upright, plus the previous targets' 100 steps after a reset)."""
    return 400 if scenarios.get(name).velocity_reset else 40


def _mixed_actions(seed: int = 0, n_random: int = 10, push: int = 40):
    """Random commands, then +200 m/s until the robot is thrown out, then -200, then random."""
    rng = np.random.RandomState(seed)
    for _ in range(n_random):
        yield rng.uniform(-env.MAX_COMMAND, env.MAX_COMMAND, size=1)
    for v in (env.MAX_COMMAND, -env.MAX_COMMAND):
        for _ in range(push):
            yield np.array([v])
    for _ in range(n_random):
        yield rng.uniform(-env.MAX_COMMAND, env.MAX_COMMAND, size=1)


def _make_contract_case(name: str, fast: bool):
    class Case(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self):
            return env.load(name, seed=7, fast=fast)

        def make_action_sequence(self):
            yield from _mixed_actions(push=_push(name))

        def test_action_sequence_ends_episodes(self):
            ends = []
            self.environment.reset()
            for action in self.make_action_sequence():
                ts = self.environment.step(action)
                if ts.last():
                    ends.append((ts.reward, ts.discount))
            self.assertGreaterEqual(len(ends), 2)
            self.assertIn((0.0, 0.0), ends)  # terminated: reward 0, discount 0

    Case.__name__ = Case.__qualname__ = (
        f"TestContract_{name.replace('-', '_')}_{'fast' if fast else 'dm_control'}"
    )
    return Case


for _name in ALL:
    for _fast in PATHS:
        _case = _make_contract_case(_name, _fast)
        globals()[_case.__name__] = _case
del _name, _fast, _case


# --- the MJCF ------------------------------------------------------------------------------

_NAMED = {
    "body": (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
    "joint": (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
    "site": (mujoco.mjtObj.mjOBJ_SITE, "nsite"),
    "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
    "sensor": (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor"),
    "camera": (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
    "light": (mujoco.mjtObj.mjOBJ_LIGHT, "nlight"),
}


@pytest.mark.parametrize("name", ALL)
def test_every_mjcf_element_is_named(name):
    m = env.load(name).physics.model.ptr
    for kind, (obj, count) in _NAMED.items():
        n = getattr(m, count)
        assert n > 0, kind
        names = [mujoco.mj_id2name(m, obj, i) for i in range(n)]
        assert all(names), f"unnamed {kind}: {names}"
        assert len(set(names)) == n, f"duplicate {kind} names: {names}"
    cameras = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)}
    assert {"side", "tracking"} <= cameras
    assert m.nbody == 4 and m.njnt == 3 and m.nu == 2  # world, chassis, two wheels


# --- specs, values --------------------------------------------------------------------------


def _check_against_spec(e, ts):
    spec = e.observation_spec()
    assert list(ts.observation) == list(spec)
    for key, value in ts.observation.items():
        assert value.shape == spec[key].shape, key
        assert value.dtype == spec[key].dtype, key
        spec[key].validate(value)
        assert np.all(np.isfinite(value)), key
    if not ts.first():
        assert 0.0 <= ts.reward <= 1.0
        assert ts.discount in (0.0, 1.0)
        e.reward_spec().validate(np.asarray(ts.reward))
        e.discount_spec().validate(np.asarray(ts.discount))


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("name", ALL)
def test_observations_match_specs_and_are_finite(name, fast):
    e = env.load(name, seed=1, fast=fast)
    ts = e.reset()
    assert ts.first() and ts.reward is None and ts.discount is None
    _check_against_spec(e, ts)
    n_last = 0
    for action in _mixed_actions(seed=2, push=_push(name)):
        ts = e.step(action)
        _check_against_spec(e, ts)
        n_last += ts.last()
    assert n_last >= 2
    spec = e.action_spec()
    assert spec.shape == (1,) and spec.minimum == -200.0 and spec.maximum == 200.0


@pytest.mark.parametrize("name", ALL)
def test_observation_values_are_the_physics(name):
    e = env.load(name, seed=4)
    ts = e.reset()
    for _ in range(5):
        ts = e.step([3.0 * ts.observation["pitch"][0]])
    ph = e.physics
    sc = e.scenario
    assert ts.observation["pitch"][0] == ph.pitch_reading(sc.pitch_reading)
    assert ts.observation["pitch_rate"][0] == ph.pitch_rate()
    np.testing.assert_array_equal(ts.observation["wheel_speed"], ph.wheel_speeds())
    np.testing.assert_array_equal(ts.observation["orientation"], ph.orientation())
    assert e.reading() == ts.observation["pitch"][0]


# --- determinism ------------------------------------------------------------------------------


def _pitch_sequence(e, actions):
    out = []
    for a in actions:
        ts = e.step(a)
        out.append(np.nan if ts.first() else ts.observation["pitch"][0])
    return np.array(out)


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_trajectory(name, fast):
    actions = list(_mixed_actions(seed=3, n_random=30, push=_push(name)))
    a = _pitch_sequence(env.load(name, seed=11, fast=fast), actions)
    b = _pitch_sequence(env.load(name, seed=11, fast=fast), actions)
    c = _pitch_sequence(env.load(name, seed=12, fast=fast), actions)
    assert np.array_equal(a, b, equal_nan=True)  # bit for bit
    assert np.isnan(a).sum() >= 2  # went through resets
    assert not np.array_equal(a, c, equal_nan=True)


@pytest.mark.parametrize("name", [n for n in ALL if scenarios.get(n).init_tilt > 0])
def test_successive_resets_differ(name):
    e = env.load(name, seed=5)
    tilts = []
    for _ in range(6):
        e.reset()
        tilts.append(e.physics.pitch())
    assert len(set(tilts)) == len(tilts)
    assert max(abs(t) for t in tilts) <= e.scenario.init_tilt
    assert np.std(tilts) > 0.1  # spread over +-1 degree, not a rounding jitter


@pytest.mark.parametrize("name", [n for n in ALL if scenarios.get(n).init_tilt == 0])
def test_zero_tilt_resets_to_the_spawn_pose(name):
    # (a running reset's wait then moves it: tests/test_gazebo.py)
    e = env.load(name, seed=5, reset_wait=0.0)
    for _ in range(3):
        e.reset()
        assert e.physics.pitch() == 0.0


def test_random_state_seed_is_accepted():
    a = env.load("paper", seed=np.random.RandomState(9))
    b = env.load("paper", seed=9)
    a.reset()
    b.reset()
    assert a.physics.pitch() == b.physics.pitch()


_PATH_CASES = [(n, {}) for n in ALL] + [
    ("paper", {"control_period": 5}),
    ("learnable", {"control_period": 3, "command_hold": 0.01}),
]


@pytest.mark.parametrize("name, overrides", _PATH_CASES)
def test_fast_path_is_dm_controls_path_bit_for_bit(name, overrides):
    """Same actions (a noisy P controller with kicks), same TimeSteps, bit for bit."""
    # A 300-iteration cap so that truncations (discount 1) are compared too.
    envs = [env.load(name, seed=21, fast=fast, max_iterations=300, **overrides) for fast in PATHS]
    steps = [e.reset() for e in envs]
    rng = np.random.RandomState(0)
    n_last = 0
    for k in range(1500):
        pitch = 0.0 if steps[0].first() else steps[0].observation["pitch"][0]
        kick = rng.uniform(-200, 200) if k % 97 < 8 else rng.normal(0.0, 0.5)
        action = np.array([3.0 * pitch + kick])
        steps = [e.step(action) for e in envs]
        fast, slow = steps
        assert fast.step_type == slow.step_type
        assert fast.reward == slow.reward and fast.discount == slow.discount
        for key in slow.observation:
            assert np.array_equal(fast.observation[key], slow.observation[key]), (k, key)
        n_last += fast.last()
    assert n_last >= 3
    assert envs[0].iteration == envs[1].iteration
    assert envs[0].physics.data.time == envs[1].physics.data.time
    assert np.array_equal(envs[0].physics.data.qpos, envs[1].physics.data.qpos)
    assert np.array_equal(envs[0].physics.data.qvel, envs[1].physics.data.qvel)


@pytest.mark.parametrize("name", ALL)
def test_advance_is_step_without_the_timestep(name):
    a, b = env.load(name, seed=8), env.load(name, seed=8)
    ra = a.reset_reading()
    ts = b.reset()
    assert ra == ts.observation["pitch"][0]
    for _ in range(3000):
        ra, out, truncated = a.advance(3.0 * ra + 0.3)
        ts = b.step([3.0 * ts.observation["pitch"][0] + 0.3])
        assert ra == ts.observation["pitch"][0]
        assert (out or truncated) == ts.last()
        if ts.last():
            assert ts.discount == (0.0 if out else 1.0)
            ra = a.reset_reading()
            ts = b.step([0.0])  # dm_env: the step after LAST resets
            assert ts.first() and ra == ts.observation["pitch"][0]


# --- episode ends -----------------------------------------------------------------------------


@pytest.mark.parametrize("fast", PATHS)
def test_truncation_at_max_iterations(fast):
    e = env.load("learnable", seed=0, fast=fast, max_iterations=50)
    ts = e.reset()
    for k in range(1, 51):
        ts = e.step([3.0 * ts.observation["pitch"][0]])
        assert abs(ts.observation["pitch"][0]) < e.scenario.pitch_limit
        assert ts.reward == 1.0 and ts.discount == 1.0
        assert ts.step_type == (dm_env.StepType.LAST if k == 50 else dm_env.StepType.MID)
    assert e.iteration == 50
    assert e.step([0.0]).first()
    assert e.iteration == 0


def test_advance_reports_truncation_at_max_iterations():
    e = env.load("learnable", seed=0, max_iterations=50)
    r = e.reset_reading()
    flags = []
    for _ in range(50):
        r, out, truncated = e.advance(3.0 * r)
        flags.append((out, truncated))
    assert flags[-1] == (False, True)
    assert all(f == (False, False) for f in flags[:-1])


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("name", ALL)
def test_termination_gives_reward_zero_and_discount_zero(name, fast):
    e = env.load(name, seed=0, fast=fast)
    ts = e.reset()
    limit = e.scenario.pitch_limit
    # A held wheel lets a free robot fall; with every velocity reset it only creeps, so
    # there a constant command drives it out.
    command = 10.0 if e.scenario.velocity_reset else 0.0
    while not ts.last():
        ts = e.step([command])
        if not ts.last():
            assert abs(ts.observation["pitch"][0]) < limit
            assert ts.reward == 1.0 and ts.discount == 1.0
    assert abs(ts.observation["pitch"][0]) >= limit
    assert ts.reward == 0.0 and ts.discount == 0.0
    assert 50 < e.iteration < e.scenario.max_iterations


@pytest.mark.parametrize("fast", PATHS)
def test_falling_on_the_last_iteration_is_a_termination(fast):
    """Leaving the limit on iteration max_iterations: discount 0 on both paths."""
    probe = env.load("paper", seed=0)
    probe.reset()
    n = 0
    while not probe.advance(0.0)[1]:
        n += 1
    e = env.load("paper", seed=0, fast=fast, max_iterations=n + 1)
    e.reset()
    for _ in range(n + 1):
        ts = e.step([0.0])
    assert ts.last() and e.iteration == n + 1
    assert ts.reward == 0.0 and ts.discount == 0.0


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(fast, bad):
    e = env.load("learnable", seed=0, fast=fast)
    e.reset()
    e.step([1.0])
    t = e.physics.data.time
    with pytest.raises(ValueError, match="finite"):
        e.step([bad])
    assert e.physics.data.time == t  # nothing was simulated
    assert e.step([1.0]).mid()


@pytest.mark.parametrize("fast", PATHS)
def test_commands_are_clipped_to_200(fast):
    e = env.load("learnable", seed=0, fast=fast)
    e.reset()
    e.step([1e6])
    np.testing.assert_allclose(e.physics.command(), [200.0, 200.0])
    e.step([-1e6])
    np.testing.assert_allclose(e.physics.command(), [-200.0, -200.0])


def test_command_hold_applies_commands_at_10_hz():
    """The plugin's 0.1 s hold: a command reaches the servos only every 100 iterations."""
    e = env.load("learnable", seed=0, command_hold=0.1, com_x=model.COM_OVER_AXLE_X)
    e.reset_reading()
    applied = []
    for k in range(250):
        e.advance(0.001 * (k + 1))
        applied.append(e.physics.command()[0])
    assert applied[0] == pytest.approx(0.001)
    assert applied[99] == pytest.approx(0.001)  # iterations 1..100 use the first command
    assert applied[100] == pytest.approx(0.101)  # the 101st command, at t = 0.1 s
    assert applied[199] == pytest.approx(0.101)
    assert applied[200] == pytest.approx(0.201)
    assert len(set(applied)) == 3
