"""The authors' Gazebo world (``replication.world.gazebo``, the ``gazebo`` scenario).

Each mechanism on its own, with numbers worked by hand; the registered values against the
authors' data they were counted from; every path bit for bit; bad fields refused before
anything is compiled.
"""

import math

import gymnasium
import mujoco
import numpy as np
import pytest

import replication
from replication import authors, env, evidence
from replication.world import model, scenarios
from replication.world.scenarios import ScenarioError

#: ``gazebo`` with the command before the steps and no wait at running resets, so that
#: the other mechanisms can be followed step by step.
BASE = {"publish_after_steps": False, "reset_wait": 0.0}
#: ... and one physics step per iteration, so steps can be counted by hand.
ONE_STEP = {"steps_per_iteration": (), **BASE}
R = model.WHEEL_RADIUS
#: One physics step's change of the quaternion-y reading at 5 N m, in its "degrees".
STEP_DEG = 4.34e-4 * scenarios.QUAT_Y_SCALE


# --- registered values come from the authors' data ------------------------------------------
def test_registered_step_counts_are_the_ones_counted_in_the_authors_trace():
    d = np.diff(evidence.authors_prefill_qy())[evidence.PREFILL_SKIP :]
    q, fit = evidence.quantum(d)
    counts = evidence.step_counts(evidence.steps_per_iteration(d, q))
    assert tuple(counts) == scenarios.GAZEBO_STEP_COUNTS
    shares = np.asarray(scenarios.GAZEBO_STEP_COUNTS) / sum(scenarios.GAZEBO_STEP_COUNTS)
    np.testing.assert_allclose(scenarios.get("gazebo").steps_per_iteration, shares)
    assert q == pytest.approx(4.34e-4, rel=0.005)
    assert fit > 0.95


def test_registered_stale_share_is_the_one_counted_in_the_authors_log():
    counted = evidence.stale_after_failure(authors.episode_log()["length"])
    assert counted == scenarios.GAZEBO_STALE_AFTER_FAILURE == (26, 31)
    assert scenarios.get("gazebo").stale_first_reading == pytest.approx(26 / 31)


def test_gazebo_uses_the_plugins_default_torque_and_the_codes_reading():
    sc = scenarios.get("gazebo")
    assert sc.torque_limit == 5.0  # wheelTorque's default; <torque>10</torque> is not read
    assert sc.pitch_reading == "quat_y" and sc.pitch_limit == scenarios.CODE_PITCH_LIMIT
    assert sc.command_hold == pytest.approx(0.1)  # updateRate 10
    assert sc.velocity_reset and sc.targets_survive_reset and sc.stepwise
    assert not scenarios.get("paper").stepwise


# --- velocity reset -------------------------------------------------------------------------
def _manual(sc, command, steps, zero_every_step=True):
    """The bare physics: place at rest, set the targets, zero qvel before each mj_step."""
    e = env.load(sc, seed=0)
    e.reset_reading()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    d.ctrl[:] = command / R
    out = [d.qpos.copy()]
    for k in range(steps):
        if zero_every_step or k == 0:
            d.qvel[:] = 0.0
        mujoco.mj_step(m, d)
        out.append(d.qpos.copy())
    return np.array(out)


def test_velocities_are_zeroed_before_every_physics_step_not_once_per_iteration():
    sc = scenarios.get("gazebo", **ONE_STEP, control_period=3, command_hold=0.0)
    e = env.load(sc, seed=0)
    e.reset_reading()
    qpos = [e.physics.data.qpos.copy()]
    for _ in range(20):
        e.advance(-10.0)
        qpos.append(e.physics.data.qpos.copy())
    every = _manual(sc, -10.0, 60)[::3]
    once = _manual(sc, -10.0, 60, zero_every_step=False)[::3]
    np.testing.assert_array_equal(np.array(qpos), every)  # bit for bit
    assert np.abs(np.array(qpos) - once).max() > 1e-4


def test_momentum_does_not_build_each_steps_rate_is_its_own_acceleration_times_dt():
    sc = scenarios.get("gazebo", **ONE_STEP, command_hold=0.0)
    e = env.load(sc, seed=0)
    e.reset_reading()
    d = e.physics.data
    dt = sc.physics_dt
    rates = []
    for _ in range(200):
        e.advance(-10.0)
        # from rest, the velocity after a step is that step's acceleration times dt
        np.testing.assert_allclose(d.qvel, d.qacc * dt, rtol=1e-9, atol=1e-12)
        rates.append(d.qvel[4])
    rates = np.abs(rates[10:])
    assert rates.max() / rates.min() < 1.05  # no build-up over 190 steps
    # The same robot and command without the reset: the rate accumulates over the steps
    # (until the wheels reach their target speed) to several times one step's.
    free = env.load(sc.replace(velocity_reset=False, servo_gain=model.DEFAULT_SERVO_GAIN))
    free.reset_reading()
    for _ in range(5):
        free.advance(-10.0)
    assert abs(free.physics.data.qvel[4]) > 4 * rates.max()


def test_the_quantum_is_the_authors_one_at_5_n_m_and_twice_it_at_10():
    def quantum(torque):
        qy = _manual(scenarios.get("gazebo", **BASE, torque_limit=torque), -10.0, 60)[:, 5]
        return np.median(np.diff(qy)[10:])

    q5, q10 = quantum(5.0), quantum(10.0)
    trace_q, _ = evidence.quantum(np.diff(evidence.authors_prefill_qy())[evidence.PREFILL_SKIP :])
    assert q5 == pytest.approx(trace_q, rel=0.01)  # measured here: 4.338e-4 vs 4.340e-4
    assert q10 == pytest.approx(2 * q5, rel=0.01)
    # ... and it is (nearly) the free-floating counter-rotation 2 fmax dt^2 / I (ODE too)
    assert q5 == pytest.approx(4.3435e-4, rel=0.01)


def test_every_saturating_command_gives_the_same_quantum():
    sc = scenarios.get("gazebo", **BASE)
    steps = [np.median(np.diff(_manual(sc, -v, 40)[:, 5])[10:]) for v in (10, 50, 200)]
    assert steps[0] == pytest.approx(steps[1], rel=1e-6) == pytest.approx(steps[2], rel=1e-6)


def test_an_unclipped_target_is_reached_within_one_step_as_odes_joint_motor_does():
    """kv dt / I = 146: the implicit damper takes a free wheel to 99.3 % of its target."""
    e = env.load("gazebo", seed=0)
    e.reset_reading()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    target = 0.01 / R  # 0.32 rad/s: kv * target = 3.2 N m < 5, unclipped
    d.ctrl[:] = target
    d.qvel[:] = 0.0
    d.qpos[2] += 0.01  # lift the robot off the floor: the wheels turn freely
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d)
    spin = e.physics.wheel_speeds()
    a = scenarios.GAZEBO_SERVO_GAIN * 0.001 / model.WHEEL_INERTIA[1]
    assert a == pytest.approx(146.1, rel=0.01)
    assert abs(d.actuator_force[0]) < 5.0  # not clipped
    np.testing.assert_allclose(spin / target, 0.99, atol=0.01)


# --- the diff-drive plugin's clock and reset --------------------------------------------------
def _targets(e):
    return float(e.physics.data.ctrl[0]) * R


def test_updates_come_every_100_steps_at_the_start_of_the_step_after_the_period():
    e = env.load("gazebo", seed=0, **ONE_STEP)
    e.reset_reading()
    seen = []
    for k in range(1, 320):
        e.advance(10.0 if k < 150 else -10.0)  # iteration k runs physics step k - 1
        seen.append(_targets(e))
    seen = np.array(seen)
    # steps 0..100 (iterations 1..101): the first episode's targets are 0
    assert (seen[:101] == 0.0).all()
    # the update at the start of step 101 (t = 0.101 s > 0.1 s) takes the newest command
    assert (seen[101:201] == 10.0).all()
    # the next at step 201: the command has been -10 since iteration 150
    assert (seen[201:301] == -10.0).all() and seen[301] == -10.0


def test_targets_survive_a_reset_until_the_first_update_then_the_newest_command_acts():
    e = env.load("gazebo", seed=0, **ONE_STEP, stale_first_reading=None)
    e.reset_reading()
    for _ in range(150):
        e.advance(10.0)  # the update at step 101 set +10
    assert _targets(e) == 10.0
    e.reset_reading()
    assert _targets(e) == 10.0  # Reset() leaves the joint targets
    seen = []
    for _ in range(110):
        e.advance(-10.0)
        seen.append(_targets(e))
    assert (np.array(seen[:101]) == 10.0).all()  # the old targets act for 101 steps
    assert (np.array(seen[101:]) == -10.0).all()


def test_without_surviving_targets_the_first_command_acts_at_once():
    e = env.load("gazebo", seed=0, **ONE_STEP, targets_survive_reset=False)
    e.reset_reading()
    e.advance(10.0)
    assert _targets(e) == 10.0
    for _ in range(50):
        e.advance(-10.0)
    assert _targets(e) == 10.0  # held for 100 steps from step 0
    e.reset_reading()
    e.advance(-25.0)
    assert _targets(e) == -25.0


def test_a_reset_wait_runs_the_old_targets_for_a_period_then_the_cleared_command():
    e = env.load("gazebo", seed=0, **{**ONE_STEP, "reset_wait": 0.5}, stale_first_reading=None)
    e.reset_reading()
    for _ in range(150):
        e.advance(-10.0)
    e.reset_reading()
    assert e.physics.data.time == pytest.approx(0.5)
    assert _targets(e) == 0.0  # Reset() cleared the command; the update at 0.101 s took it
    # the old targets acted for 101 steps: the pitch moved by about 101 quanta
    qy = e.physics.orientation()[2]
    assert qy == pytest.approx(101 * 4.34e-4, rel=0.05)


# --- the loop's timing ------------------------------------------------------------------------
def test_iteration_lengths_follow_the_histogram_from_the_tasks_random():
    shares = (0.1, 0.3, 0.6)
    e = env.load("gazebo", seed=4, **BASE, steps_per_iteration=shares, pitch_limit=90.0)
    e.reset_reading()
    n = []
    t = e.physics.data.time
    for _ in range(6000):
        e.advance(10.0 if len(n) % 400 < 200 else -10.0)
        n.append(round((e.physics.data.time - t) / 0.001))
        t = e.physics.data.time
    counts = np.bincount(n, minlength=3) / len(n)
    np.testing.assert_allclose(counts, shares, atol=0.02)
    again = env.load("gazebo", seed=4, **BASE, steps_per_iteration=shares, pitch_limit=90.0)
    other = env.load("gazebo", seed=5, **BASE, steps_per_iteration=shares, pitch_limit=90.0)
    for x in (again, other):
        x.reset_reading()
        for _ in range(50):
            x.advance(10.0)
    assert again.physics.data.time == pytest.approx(sum(n[:50]) * 0.001)
    assert other.physics.data.time != again.physics.data.time


def test_a_fixed_control_period_is_the_special_case():
    e = env.load("gazebo", seed=0, **ONE_STEP, control_period=4)
    e.reset_reading()
    for _ in range(10):
        e.advance(10.0)
    assert e.physics.data.time == pytest.approx(0.040)


# --- the paused reset and its stale reading -----------------------------------------------------
def _fail_episode(e, command=-200.0):
    """An episode that leaves the limit and ends as a learner's does: physics paused."""
    r = e.reset_reading()
    for _ in range(5000):
        r, out, _ = e.advance(command)
        if out:
            e.state.end_episode()
            return r
    raise AssertionError("did not leave the limit")


def test_after_a_failure_the_first_reading_is_stale_and_ends_the_episode_at_once():
    e = env.load("gazebo", seed=0, **BASE, stale_first_reading=1.0)
    last = _fail_episode(e)
    physical_before_reset = e.state.fresh_reading()
    first = e.reset_reading()
    assert first == physical_before_reset  # the previous episode's last message
    assert abs(first) >= e.scenario.pitch_limit and abs(last) >= e.scenario.pitch_limit
    r, out, _ = e.advance(10.0)
    assert r == first and out  # a zero-reward episode: it left at its first iteration
    e.state.end_episode()
    # that episode's physics ran: the next reading after the next reset is the reset pose
    # after that episode's few steps (the old targets acting), inside the limit
    first = e.reset_reading()
    assert 0 < abs(first) <= 6 * STEP_DEG
    r, out, _ = e.advance(10.0)
    assert not out


def test_with_share_zero_the_first_iteration_reads_the_new_episode():
    e = env.load("gazebo", seed=0, **BASE, stale_first_reading=0.0)
    _fail_episode(e)
    first = e.reset_reading()
    assert abs(first) >= e.scenario.pitch_limit  # the state read during the paused wait
    r, out, _ = e.advance(10.0)
    assert abs(r) <= 6 * STEP_DEG and not out


def test_the_first_episode_of_a_session_reads_fresh_and_a_seeded_reset_starts_one():
    e = env.load("gazebo", seed=0, **BASE, stale_first_reading=1.0)
    assert e.reset_reading() == 0.0
    _fail_episode(e)
    e.reseed(3)
    assert e.reset_reading() == 0.0  # a new session: nothing carries over
    assert _targets(e) == 0.0


def test_a_running_reset_waits_and_reads_afresh_a_paused_one_does_not_wait():
    # gazebo's own settings: a 1 s wait (the notebook's time.sleep(1)) where physics runs
    e = env.load("gazebo", seed=0, stale_first_reading=1.0)
    assert e.scenario.reset_wait == 1.0
    first = e.reset_reading()  # the first reset of a session: physics running
    assert e.physics.data.time == pytest.approx(1.0) and first == e.state.fresh_reading()
    _fail_episode(e)  # a learner's episode ends paused
    stale = e.state.fresh_reading()
    assert e.reset_reading() == stale and e.physics.data.time == 0.0  # paused: no wait
    for _ in range(20):
        e.advance(10.0)  # advance() leaves physics running (a pre-fill, a rollout)
    e.reset_reading()
    assert e.physics.data.time == pytest.approx(1.0)  # running again: the wait


def test_the_training_loop_publishes_after_the_steps():
    # cell 28: unpause, publish, read, pause: an iteration's steps run under the previous
    # command (cell 22's pre-fill publishes first)
    def trajectory(after):
        e = env.load(
            "gazebo", seed=0, **{**ONE_STEP, "publish_after_steps": after}, command_hold=0.0
        )
        e.reset_reading()
        out = []
        for v in (10.0, -25.0, 50.0, -100.0, 200.0):
            e.advance(v, training=True)  # an iteration of the training loop
            out.append((_targets(e), e.physics.data.qpos.copy()))
        return out

    before, after = trajectory(False), trajectory(True)
    assert [t for t, _ in before] == [t for t, _ in after] == [10.0, -25.0, 50.0, -100.0, 200.0]
    # each step of "after" is the step "before" took one iteration earlier's command
    sc = scenarios.get("gazebo", **ONE_STEP, command_hold=0.0)
    manual = []
    e = env.load(sc, seed=0)
    e.reset_reading()
    m, d = e.physics.model.ptr, e.physics.data.ptr
    for v in (0.0, 10.0, -25.0, 50.0, -100.0):  # the previous command acts
        d.ctrl[:] = v / R
        d.qvel[:] = 0.0
        mujoco.mj_step(m, d)
        manual.append(d.qpos.copy())
    for (_, q), ref in zip(after, manual, strict=True):
        np.testing.assert_array_equal(q, ref)
    assert not np.array_equal(before[2][1], after[2][1])
    # the pre-fill loop, rollouts and dm_env steps publish first in any world
    e = env.load("gazebo", seed=0, **{**ONE_STEP, "publish_after_steps": True}, command_hold=0.0)
    e.reset_reading()
    e.advance(10.0)
    np.testing.assert_array_equal(e.physics.data.qpos, before[0][1])


def test_a_networks_iterations_draw_their_own_number_of_steps():
    from replication.agents import DQNAgent, DQNConfig, Exploration

    sc = scenarios.get(
        "gazebo",
        steps_per_iteration=(0.0, 1.0),
        network_steps_per_iteration=(0.0, 0.0, 0.0, 1.0),
        reset_wait=0.0,
        pitch_limit=90.0,
        max_iterations=50,
    )
    for start, per in ((1.0, 1), (0.0, 3)):  # every action random: 1 step; every greedy: 3
        cfg = DQNConfig(hidden=(4,), prefill=0, exploration=Exploration(start=start, decay=1.0))
        e = env.load(sc, seed=0)
        ag = DQNAgent(cfg, np.random.default_rng(0), 50, sc.pitch_limit)
        length, _, truncated = ag.simulate(e, 0, 1)
        assert truncated and length == 50
        assert e.physics.steps_taken() == per * 50


# --- bit for bit on every path ------------------------------------------------------------------
def _actions(n=2500, seed=0):
    rng = np.random.default_rng(seed)
    return rng.choice(env.PAPER_ACTIONS, size=n)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"stale_first_reading": None, "reset_wait": 0.2}, {"steps_per_iteration": ()}],
)
def test_fast_dm_control_and_gymnasium_paths_are_bit_identical(overrides):
    actions = _actions()
    runs = []
    for fast in (True, False):
        e = env.load("gazebo", seed=7, fast=fast, **overrides)
        ts = e.reset()
        rows = []
        for a in actions:
            ts = e.step(np.array([a]))
            rows.append((ts.observation["pitch"][0], ts.reward, float(e.physics.data.time)))
        runs.append(rows)
    g = gymnasium.make(replication.GYM_ID, scenario="gazebo", actions="continuous", **overrides)
    g.unwrapped.dm_env.reseed(7)  # the same task random as env.load(seed=7)
    g.unwrapped.dm_env.state.forget()
    obs, _ = g.reset()
    rows, done = [], False
    for a in actions:
        if done:
            obs, _ = g.reset()
            rows.append(None)  # dm_env's step after LAST is the reset
            done = False
            continue
        obs, reward, term, trunc, _ = g.step(np.array([a], dtype=np.float32))
        rows.append((float(obs[0]), reward, float(g.unwrapped.dm_env.physics.data.time)))
        done = term or trunc
    assert runs[0] == runs[1]
    ends = sum(1 for r in runs[0] if r[1] is None)
    assert ends >= 2
    for dm_row, gym_row in zip(runs[0], rows, strict=True):
        if gym_row is None:
            assert dm_row[1] is None
            continue
        assert np.float32(dm_row[0]) == np.float32(gym_row[0])
        assert dm_row[1] == gym_row[1] and dm_row[2] == gym_row[2]


# --- bad input is refused before anything is compiled -----------------------------------------
@pytest.mark.parametrize(
    "overrides, needle",
    [
        ({"steps_per_iteration": (0.5, -0.1, 0.6)}, "'steps_per_iteration'"),
        ({"steps_per_iteration": (0.2, 0.2)}, "sum to 0.4, not 1"),
        ({"steps_per_iteration": (1.0,)}, "all the weight on the first"),
        ({"steps_per_iteration": (0.5, math.nan, 0.5)}, "'steps_per_iteration'"),
        ({"steps_per_iteration": "0.5 0.5"}, "'steps_per_iteration'"),
        ({"steps_per_iteration": (1 / 17,) * 17}, "too long"),
        ({"velocity_reset": 1}, "'velocity_reset' is 1; allowed: True or False"),
        ({"velocity_reset": "yes"}, "'velocity_reset'"),
        ({"targets_survive_reset": 0}, "'targets_survive_reset'"),
        ({"stale_first_reading": 1.5}, "'stale_first_reading' is 1.5"),
        ({"stale_first_reading": True}, "'stale_first_reading' is True"),
        ({"reset_wait": -1.0}, "'reset_wait' is -1.0"),
        ({"publish_after_steps": 1}, "'publish_after_steps' is 1"),
        ({"network_steps_per_iteration": (0.2, 0.2)}, "sum to 0.4, not 1"),
        ({"command_hold": 0.1005}, "a whole number of physics steps"),
    ],
)
def test_bad_gazebo_fields_raise_scenario_error_before_compiling(monkeypatch, overrides, needle):
    def compile_nothing(*args, **kwargs):
        raise AssertionError("compiled before validating")

    monkeypatch.setattr(env, "make_physics", compile_nothing)
    with pytest.raises(ScenarioError) as err:
        env.load("gazebo", **overrides)
    assert needle in str(err.value)


def test_an_empty_histogram_and_a_list_from_json_are_accepted():
    assert scenarios.get("gazebo", steps_per_iteration=[]).steps_per_iteration == ()
    sc = scenarios.get("gazebo", steps_per_iteration=[0.25, 0.75])
    assert sc.steps_per_iteration == (0.25, 0.75)
