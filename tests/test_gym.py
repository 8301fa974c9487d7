"""The Gymnasium adapter: both env checkers, make kwargs, seeding, the paper's actions."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import replication
from replication import env
from replication.world import gym_env, scenarios
from replication.world.scenarios import ScenarioError


def _make(**kwargs):
    return gymnasium.make(replication.GYM_ID, **kwargs)


@pytest.mark.parametrize("name", scenarios.names())
@pytest.mark.parametrize("kwargs", [{}, {"pitch_rate": True}, {"actions": "normalized"}])
def test_gymnasium_env_checker_passes_without_warnings(name, kwargs):
    e = gym_env.BalanceRobotEnv(name, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(e, skip_render_check=True)


@pytest.mark.parametrize("kwargs", [{}, {"pitch_rate": True}, {"actions": "normalized"}])
def test_sb3_env_checker_passes_without_warnings(kwargs):
    e = gym_env.BalanceRobotEnv("learnable", **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(e, warn=True)


@pytest.mark.parametrize("checker", [gym_check_env, sb3_check_env])
def test_checkers_only_ask_continuous_m_per_s_to_be_normalised(checker):
    e = gym_env.BalanceRobotEnv("learnable", actions="continuous")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        checker(e, skip_render_check=True) if checker is gym_check_env else checker(e)
    messages = [str(w.message) for w in caught]
    assert messages and all("symmetric and normalized" in m for m in messages), messages


def test_normalized_actions_scale_to_200():
    e = gym_env.BalanceRobotEnv("learnable", actions="normalized")
    assert e.action_space.low[0] == -1.0 and e.action_space.high[0] == 1.0
    e.reset(seed=0)
    e.step(np.array([0.25], np.float32))
    np.testing.assert_allclose(e.dm_env.physics.command(), [50.0, 50.0])


def test_make_with_scenario_and_overrides():
    e = _make(scenario="learnable", max_iterations=30, control_period=2)
    inner = e.unwrapped
    assert isinstance(inner, gym_env.BalanceRobotEnv)
    assert inner.scenario == scenarios.get("learnable", max_iterations=30, control_period=2)
    assert e.action_space == gymnasium.spaces.Discrete(10)
    assert e.observation_space.shape == (1,) and e.observation_space.dtype == np.float32
    assert e.metadata["render_fps"] == 500  # one iteration = 2 physics steps of 1 ms
    e.close()
    e = _make(scenario="learnable", max_iterations=30, actions="continuous")
    assert e.action_space.shape == (1,) and e.action_space.high[0] == 200.0
    obs, info = e.reset(seed=0)
    for k in range(1, 31):
        obs, reward, terminated, truncated, info = e.step(np.array([3.0 * obs[0]], np.float32))
        assert not terminated and truncated == (k == 30)
    assert info["iteration"] == 30
    e.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"scenario": "no-such-scenario"}, "allowed: paper, gazebo, original-code, learnable"),
        ({"scenario": "paper", "contrl_period": 2}, "contrl_period"),
        ({"scenario": "paper", "control_period": 0}, "control_period"),
    ],
)
def test_bad_scenario_raises_scenario_error(kwargs, match):
    with pytest.raises(ScenarioError, match=match):
        _make(**kwargs)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="actions"):
        gym_env.BalanceRobotEnv("paper", actions="binary")
    with pytest.raises(ValueError, match="render_mode"):
        gym_env.BalanceRobotEnv("paper", render_mode="human")
    e = gym_env.BalanceRobotEnv("paper", actions="continuous")
    e.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        e.step(np.array([np.nan], dtype=np.float32))


def test_discrete_actions_are_the_papers_velocities():
    assert gym_env.PAPER_ACTIONS == (-200, -100, -50, -25, -10, 10, 25, 50, 100, 200)
    e = gym_env.BalanceRobotEnv("learnable")
    for index, v in enumerate(gym_env.PAPER_ACTIONS):
        e.reset(seed=index)
        e.step(index)
        np.testing.assert_allclose(e.dm_env.physics.command(), [v, v])


def _rollout(e, seed, actions):
    obs, _ = e.reset(seed=seed)
    out = [obs.copy()]
    for a in actions:
        obs, reward, terminated, truncated, _ = e.step(a)
        out.append(np.append(obs, reward))
        if terminated or truncated:
            obs, _ = e.reset()
            out.append(obs.copy())
    return np.concatenate(out)


def test_same_seed_same_trajectory():
    actions = np.random.RandomState(0).randint(0, 10, size=400)
    a = _rollout(_make(scenario="paper", pitch_rate=True), 3, actions)
    b = _rollout(_make(scenario="paper", pitch_rate=True), 3, actions)
    c = _rollout(_make(scenario="paper", pitch_rate=True), 4, actions)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:2], c[:2])


def test_seeded_episodes_are_env_loads():
    """reset(seed=s) gives the dm_env episodes of env.load(scenario, seed=s)."""
    g = gym_env.BalanceRobotEnv("original-code", pitch_rate=True)
    d = env.load("original-code", seed=17)
    obs, _ = g.reset(seed=17)
    ts = d.reset()
    for k in range(300):
        if ts.last():
            obs, _ = g.reset()
            ts = d.reset()
        assert obs[0] == np.float32(ts.observation["pitch"][0])
        assert obs[1] == np.float32(ts.observation["pitch_rate"][0])
        index = k % 10
        obs, reward, terminated, truncated, _ = g.step(index)
        ts = d.step([gym_env.PAPER_ACTIONS[index]])
        assert reward == ts.reward
        assert (terminated or truncated) == ts.last()
        assert terminated == (ts.last() and ts.discount == 0.0)


def test_termination_and_truncation():
    e = gym_env.BalanceRobotEnv("learnable", max_iterations=40, actions="continuous")
    obs, _ = e.reset(seed=0)
    for k in range(1, 41):
        obs, reward, terminated, truncated, _ = e.step(np.array([3.0 * obs[0]], np.float32))
        assert reward == 1.0 and not terminated
        assert truncated == (k == 40)
    e.reset(seed=0)
    for _ in range(100):
        obs, reward, terminated, truncated, _ = e.step(np.array([200.0], np.float32))
        if terminated:
            break
    assert terminated and not truncated and reward == 0.0
    assert abs(obs[0]) >= e.scenario.pitch_limit


def test_gymnasium_env_checker_renders_without_warnings():
    e = _make(scenario="paper", render_mode="rgb_array", render_size=(48, 64)).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(e)


def test_render_rgb_array():
    e = _make(scenario="learnable", render_mode="rgb_array", render_size=(48, 64))
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # a picture, not a blank
    assert gym_env.BalanceRobotEnv("paper").render() is None


def test_default_scenario_is_learnable():
    e = _make()
    assert e.unwrapped.scenario == scenarios.get("learnable")
    assert gym_env.BalanceRobotEnv().scenario == scenarios.get("learnable")


def _policies(e, seed, episodes=12):
    """Observations (raw, before clipping) of random and bang-bang episodes."""
    rng = np.random.default_rng(seed)
    seen = []
    for ep in range(episodes):
        e.reset(seed=seed + ep)
        for t in range(2000):
            a = [int(rng.integers(10)), 9, 0 if t % 2 else 9][ep % 3]
            obs, _, terminated, truncated, _ = e.step(a)
            inner = e.dm_env
            seen.append((inner.physics.pitch_reading(e.scenario.pitch_reading), inner.pitch_rate()))
            assert e.observation_space.contains(obs)
            if terminated or truncated:
                break
    return np.array(seen)


@pytest.mark.parametrize("name", scenarios.names())
def test_observation_bounds_hold_what_episodes_reach(name):
    """Random and bang-bang +-200 m/s episodes stay inside the bounds: nothing clipped."""
    e = gym_env.BalanceRobotEnv(name, pitch_rate=True)
    seen = np.abs(_policies(e, seed=0))
    high = e.observation_space.high
    assert np.all(seen < high), (seen.max(axis=0), high)
    assert e.scenario.pitch_limit < high[0] <= e.scenario.pitch_limit + 5.1


@pytest.mark.parametrize("name", ["learnable", "original-code"])
def test_rate_bound_is_of_the_order_of_what_falls_reach(name):
    e = gym_env.BalanceRobotEnv(name, pitch_rate=True)
    reached = np.abs(_policies(e, seed=0))[:, 1].max()
    assert 500.0 < reached < gym_env.PITCH_RATE_BOUND <= 4 * reached


def test_pitch_bound_grows_with_the_iteration_and_stays_in_range():
    assert gym_env.pitch_bound("learnable") == pytest.approx(5.0 + gym_env.PITCH_RATE_BOUND / 1000)
    long = scenarios.get("learnable", control_period=50)
    assert gym_env.pitch_bound(long) == 90.0
    quat = scenarios.get("original-code", control_period=200)
    assert gym_env.pitch_bound(quat) == pytest.approx(env.quat_y_reading(1.0))


def test_long_iterations_are_clipped_into_the_space():
    e = gym_env.BalanceRobotEnv("learnable", pitch_rate=True, control_period=50)
    e.reset(seed=0)
    for t in range(40):
        obs, _, terminated, truncated, _ = e.step(9 if t % 2 else 0)
        assert e.observation_space.contains(obs)
        if terminated:
            break


@pytest.mark.parametrize("name", ["learnable", "original-code"])
def test_normalize_divides_by_the_bounds(name):
    raw = gym_env.BalanceRobotEnv(name, pitch_rate=True)
    norm = gym_env.BalanceRobotEnv(name, pitch_rate=True, normalize=True)
    assert norm.observation_space == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    high = raw.observation_space.high
    a, _ = raw.reset(seed=5)
    b, _ = norm.reset(seed=5)
    rates = []
    for index in np.random.RandomState(1).randint(0, 10, size=300):
        np.testing.assert_allclose(b, a / high, rtol=1e-6)
        assert norm.observation_space.contains(b)
        rates.append(abs(b[1]))
        a, _, done_a, trunc_a, _ = raw.step(index)
        b, _, done_b, trunc_b, _ = norm.step(index)
        assert (done_a, trunc_a) == (done_b, trunc_b)
        if done_a or trunc_a:
            a, _ = raw.reset()
            b, _ = norm.reset()
    assert max(rates) > 0.1  # the rate is of the pitch's order, not 1000 times it


def test_normalize_passes_both_checkers():
    e = gym_env.BalanceRobotEnv(pitch_rate=True, normalize=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(e, skip_render_check=True)
        sb3_check_env(e, warn=True)


def test_registration_caps_episodes_at_the_scenarios_max_iterations():
    """``max_episode_steps`` is the default scenario's cap (2000); the adapter truncates
    itself at the same iteration, so the TimeLimit wrapper and the adapter agree."""
    cap = scenarios.get(replication.GYM_SCENARIO).max_iterations
    assert cap == 2000
    assert gymnasium.spec(replication.GYM_ID).max_episode_steps == cap
    wrapped = _make(actions="continuous")
    assert wrapped.spec.max_episode_steps == cap
    assert gym_env.BalanceRobotEnv().scenario.name == replication.GYM_SCENARIO  # the default
    bare = gym_env.BalanceRobotEnv(actions="continuous")
    for e in (wrapped, bare):  # a P controller holds the learnable robot to the cap
        obs, _ = e.reset(seed=1)
        steps, terminated, truncated = 0, False, False
        while not (terminated or truncated or steps > cap):
            obs, reward, terminated, truncated, info = e.step(np.array([10 * obs[0]], np.float32))
            steps += 1
        assert (steps, reward, terminated, truncated) == (cap, 1.0, False, True)
        assert info["iteration"] == cap
