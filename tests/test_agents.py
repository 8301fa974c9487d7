"""The learners against numbers worked by hand."""

import numpy as np
import pytest
import reference
import torch

from replication import agents
from replication import env as env_mod
from replication.agents import (
    ConfigError,
    Discretiser,
    DQNAgent,
    DQNConfig,
    Exploration,
    QLearningAgent,
    QLearningConfig,
)
from replication.learners import networks


def qagent(**fields) -> QLearningAgent:
    return QLearningAgent(QLearningConfig(**fields), np.random.default_rng(0), max_iterations=2000)


# --- discretiser ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "x, expected",
    [(-10.0, 0), (-9.0001, 0), (-9.0, 1), (-0.0001, 9), (0.0, 10), (4.99, 14), (9.999, 19)],
)
def test_pitch_bins_are_one_degree_from_minus_ten(x, expected):
    assert Discretiser(QLearningConfig())(x) == expected


@pytest.mark.parametrize("x, expected", [(-25.0, 0), (-10.0001, 0), (10.0, 19), (99.0, 19)])
def test_out_of_range_readings_fall_in_the_edge_bins(x, expected):
    assert Discretiser(QLearningConfig())(x) == expected


def test_rate_bins_multiply_the_state_space():
    cfg = QLearningConfig(rate_edges=(-10.0, 0.0, 10.0))
    d = Discretiser(cfg)
    assert cfg.n_states == 80
    assert d(0.5, -50.0) == 10 * 4 + 0
    assert d(0.5, -10.0) == 10 * 4 + 1  # bisect_right: an edge belongs to the bin above
    assert d(0.5, 5.0) == 10 * 4 + 2
    assert d(-9.5, 11.0) == 0 * 4 + 3


# --- the two update rules, by hand -----------------------------------------------------


def test_watkins_update_by_hand():
    ag = qagent(alpha=0.8, gamma=0.999, update_rule="watkins")
    ag.update(3, 2, 1.0, 4)  # Q(4, .) = 0: 0 + 0.8 (1 + 0 - 0)
    assert ag.q[3][2] == pytest.approx(0.8)
    ag.q[4][7] = 0.5
    ag.pi[4] = 7
    ag.update(3, 2, 1.0, 4)  # 0.8 + 0.8 (1 + 0.999 * 0.5 - 0.8) = 1.3596
    assert ag.q[3][2] == pytest.approx(1.3596)
    ag.update(3, 2, -100.0, None)  # terminal: 1.3596 + 0.8 (-100 - 1.3596)
    assert ag.q[3][2] == pytest.approx(-79.72808)


def test_paper_update_as_printed_by_hand():
    ag = qagent(alpha=0.8, gamma=0.999, update_rule="paper")
    ag.update(3, 2, 1.0, 4)  # 0 + 0.8 * 1
    assert ag.q[3][2] == pytest.approx(0.8)
    ag.q[4][7] = 0.5
    ag.pi[4] = 7
    ag.update(3, 2, 1.0, 4)  # 0.8 + 0.8 (1 + 0.4995) = 2.0
    assert ag.q[3][2] == pytest.approx(1.99960)
    ag.update(3, 2, -100.0, None)  # 1.9996 - 80
    assert ag.q[3][2] == pytest.approx(-78.0004)


def test_policy_follows_the_argmax_and_keeps_ties():
    ag = qagent()
    ag.pi[5] = 4
    ag.update(5, 6, 1.0, 0)  # action 6 now strictly best
    assert ag.pi[5] == 6
    ag.update(5, 6, -100.0, None)  # it drops below the others (all 0): first maximum
    assert ag.pi[5] == 0
    ag.update(5, 3, 0.0, 0)  # a tie at 0 keeps the incumbent
    assert ag.pi[5] == 0


# --- the episodes: the compiled loops against Algorithm 1 step by step ------------------


def twins(scenario: str, **fields):
    """Two identical (agent, environment) pairs."""

    def one():
        return qagent(**fields), env_mod.load(scenario, seed=3, max_iterations=300)

    return one(), one()


@pytest.mark.parametrize("scenario", ["learnable", "gazebo", "paper"])
@pytest.mark.parametrize(
    "fields",
    [{"alpha": 0.7}, {"alpha": 0.65, "rate_edges": (-30.0, 0.0, 30.0)}, {"update_rule": "paper"}],
)
def test_the_episode_loop_equals_algorithm_1_step_by_step(scenario, fields):
    (fast, e1), (slow, e2) = twins(scenario, **fields)
    for ep in range(30):
        assert fast.run_episode(e1, ep, 30) == reference.q_episode(slow, e2, ep, 30)
        assert np.array_equal(fast.q, slow.q) and np.array_equal(fast.pi, slow.pi)
        assert fast.epsilon == slow.epsilon
    assert e1.physics.steps_taken() == e2.physics.steps_taken()


def test_goal_return_met_means_no_penalty():
    # Algorithm 1: leaving the limit after the total reward exceeded Target: no update.
    ag = qagent(goal_return=1.0)
    e = env_mod.load("learnable", seed=0)
    lengths = [ag.run_episode(e, ep, 20)[0] for ep in range(20)]
    assert min(lengths) > 2  # every episode passed its target before leaving
    assert ag.q.min() >= 0.0 and ag.q.max() > 0.0  # no -100 anywhere


def test_authors_epsilon_decays_per_random_action():
    ag = qagent(exploration=Exploration(schedule="authors", start=1.0, decay=0.999))
    length, terminated, _ = ag.run_episode(env_mod.load("learnable", seed=0), 0, 1)
    k = round(np.log(ag.epsilon) / np.log(0.999))  # random actions taken
    assert terminated and ag.epsilon == pytest.approx(0.999**k, rel=1e-12)
    assert 0.9 * length < k <= length  # nearly all: epsilon is still about 1


def test_dqn_stores_algorithm_2s_transitions():
    cfg = DQNConfig(prefill=0, updates_per_episode=0, exploration=Exploration(start=1.0))
    ag = DQNAgent(cfg, np.random.default_rng(0), 2000, limit=5.0)
    length, terminated, _ = ag.run_episode(env_mod.load("learnable", seed=0), 0, 1)
    m, n = ag.memory, length
    assert terminated and m.size == n
    assert np.array_equal(m.s[1:n], m.s2[: n - 1])  # each transition starts where one ended
    assert m.r[: n - 1].tolist() == [1.0] * (n - 1) and m.r[n - 1] == -100.0
    assert m.done[: n - 1].tolist() == [False] * (n - 1) and m.done[n - 1]
    assert abs(m.s2[n - 1]) >= 5.0 > abs(m.s[n - 1])


@pytest.mark.parametrize("scenario", ["learnable", "gazebo", "paper"])
@pytest.mark.parametrize("per_step", [0, 1])
def test_the_dqn_episode_loop_equals_algorithm_2_step_by_step(scenario, per_step):
    cfg = DQNConfig(hidden=(8, 8), prefill=100, memory=300, batch=20, updates_per_step=per_step)
    limit = env_mod.get(scenario).pitch_limit

    def one():
        agent = DQNAgent(cfg, np.random.default_rng(4), 300, limit=limit)
        return agent, env_mod.load(scenario, seed=4, max_iterations=300)

    (fast, e1), (slow, e2) = one(), one()
    for ep in range(8):
        assert fast.simulate(e1, ep, 8) == reference.dqn_episode(slow, e2, ep, 8)
        fast.update(1)
        slow.update(1)
        for k, v in fast.state_dict().items():
            assert torch.equal(v, slow.state_dict()[k])
        for f, g in zip(fast.memory.arrays, slow.memory.arrays, strict=True):
            assert np.array_equal(f, g)
    assert fast.epsilon == slow.epsilon


def test_episode_and_linear_schedules():
    ex = Exploration(schedule="episode", start=1.0, episode_decay=0.9, minimum=0.5)
    assert ex.episode_start(2, 100, 0.123) == pytest.approx(0.81)
    assert ex.episode_start(50, 100, 0.123) == 0.5
    lin = Exploration(schedule="linear", start=1.0, minimum=0.0, linear_fraction=0.5)
    assert lin.episode_start(25, 100, 0.3) == pytest.approx(0.5)
    assert lin.episode_start(80, 100, 0.3) == 0.0


# --- DQN -----------------------------------------------------------------------------


def dqn_with_constant_q(**fields) -> DQNAgent:
    """A DQN whose Q(s) = [1, 2, ..., 10] for every s (zero weights, output bias 1..10)."""
    cfg = DQNConfig(hidden=(4, 4), **fields)
    ag = DQNAgent(cfg, np.random.default_rng(0), 2000, limit=5.0)
    state = {k: torch.zeros_like(v) for k, v in ag.state_dict().items()}
    state["net.4.bias"] = torch.arange(1.0, 11.0, dtype=torch.float64)
    ag.load_state_dict(state)
    return ag


def test_authors_dqn_target_by_hand():
    ag = dqn_with_constant_q(alpha=0.7, gamma=0.9, target_rule="authors")
    ag.memory.add(0.5, 3, 1.0, 0.2, False)
    ag.memory.add(-4.9, 8, -100.0, -5.1, True)
    s, y = ag.targets(np.array([0, 1]))
    q = np.arange(1.0, 11.0)
    expected0, expected1 = q.copy(), q.copy()
    expected0[3] = 4.0 + 0.7 * (1.0 + 0.9 * 10.0)  # 11.0
    expected1[8] = 9.0 + 0.7 * -100.0  # -61.0
    np.testing.assert_allclose(y.numpy(), [expected0, expected1])
    np.testing.assert_allclose(s.numpy().ravel(), [0.5, -4.9])


def test_standard_dqn_target_by_hand():
    ag = dqn_with_constant_q(alpha=0.7, gamma=0.9, target_rule="standard")
    ag.memory.add(0.5, 3, 1.0, 0.2, False)
    ag.memory.add(-4.9, 8, -100.0, -5.1, True)
    _, y = ag.targets(np.array([0, 1]))
    assert y[0, 3].item() == pytest.approx(1.0 + 0.9 * 10.0)
    assert y[1, 8].item() == pytest.approx(-100.0)
    assert y[0, 0].item() == pytest.approx(1.0)  # untouched actions keep Q(s)


def test_replay_is_a_ring_and_samples_distinct_stored_items():
    m = agents.Replay(3)
    for i in range(5):
        m.add(float(i), i, 1.0, float(i) + 0.5, False)
    assert m.size == 3
    assert sorted(m.s.tolist()) == [2.0, 3.0, 4.0]
    idx = m.sample(np.random.default_rng(1), 3)
    assert sorted(idx.tolist()) == [0, 1, 2]
    # the seeded draw, pinned: a change of sampler changes results and must show here
    a = agents.Replay(10)
    for i in range(10):
        a.add(float(i), 0, 1.0, 0.0, False)
    assert a.sample(np.random.default_rng(7), 4).tolist() == [6, 5, 9, 8]


def test_greedy_segments_equal_the_forward_pass():
    torch.manual_seed(3)
    net = reference.torch_network((20, 20))
    w = networks.weights_of(net.state_dict())
    cuts, acts = agents.greedy_segments(w, -5.0, 5.0)
    xs = np.random.default_rng(0).uniform(-5.0, 5.0, 100_000)
    ref = np.argmax(agents.q_values(w, xs), axis=1)
    got = np.array([acts[np.searchsorted(cuts, x, side="right")] for x in xs])
    bad = np.flatnonzero(ref != got)
    if len(bad):  # only at rounding distance of a cut
        dist = np.min(np.abs(xs[bad, None] - np.array(cuts)[None, :]), axis=1)
        assert dist.max() < 1e-9
    # and the acting forward pass equals torch's
    with torch.no_grad():
        tq = net(torch.from_numpy(xs[:100, None])).numpy()
    np.testing.assert_allclose(agents.q_values(w, xs[:100]), tq, rtol=1e-12, atol=1e-12)


def test_keras_fit_splits_the_batch_into_steps_of_32():
    ag = DQNAgent(DQNConfig(prefill=0), np.random.default_rng(0), 2000, limit=5.0)
    for i in range(100):
        ag.memory.add(0.01 * i, i % 10, 1.0, 0.0, False)
    ag.update(1)
    assert ag.adam_steps == 4  # 32 + 32 + 32 + 4
    assert ag.steps == 1 and np.isfinite(ag.loss)


def test_the_network_round_trips_through_its_saved_form():
    ag = DQNAgent(DQNConfig(hidden=(6, 5)), np.random.default_rng(0), 2000, limit=5.0)
    net = reference.torch_network((6, 5))
    net.load_state_dict(ag.state_dict())
    xs = torch.linspace(-5.0, 5.0, 101, dtype=torch.float64).unsqueeze(1)
    w = ag.nets.numpy_weights(ag.row)
    with torch.no_grad():
        np.testing.assert_allclose(net(xs).numpy(), agents.q_values(w, xs.numpy().ravel()))


@pytest.mark.parametrize("loss", ["huber", "mse"])
def test_the_hand_written_update_equals_autograd_and_torch_adam(loss):
    # The stacked update (gradient by hand, Adam in elementary operations) against
    # nn.Module + autograd + torch.optim.Adam, step by step on the same minibatches.
    # (L1 is checked below: its gradient is sign(Q - y), and where y copies Q the two
    # forward passes' rounding decides the sign.)
    cfg = DQNConfig(hidden=(7, 5), prefill=0, loss=loss, fit_batch=50, lr=0.01, alpha=0.7)
    ag = DQNAgent(cfg, np.random.default_rng(1), 2000, limit=5.0)
    rng = np.random.default_rng(2)
    for i in range(300):
        ag.memory.add(rng.uniform(-5, 5), i % 10, 1.0, rng.uniform(-5, 5), i % 9 == 0)
    net = reference.torch_network(cfg.hidden)
    net.load_state_dict(ag.state_dict())
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    fn = {"l1": torch.nn.L1Loss(), "huber": torch.nn.SmoothL1Loss(), "mse": torch.nn.MSELoss()}
    for _ in range(3):
        twin = np.random.default_rng()
        twin.bit_generator.state = ag.rng.bit_generator.state
        s, y = ag.targets(ag.memory.sample(twin, cfg.batch))  # the step's minibatch
        losses = []
        for chunk in (slice(0, 50), slice(50, 100)):
            opt.zero_grad()
            value = fn[loss](net(s[chunk]), y[chunk])
            value.backward()
            opt.step()
            losses.append(value.item())
        ag.update(1)
        assert ag.loss == pytest.approx(np.mean(losses), rel=1e-9)
        for k, v in net.state_dict().items():
            np.testing.assert_allclose(ag.state_dict()[k].numpy(), v.numpy(), rtol=1e-9, atol=1e-12)
    assert ag.adam_steps == 6


@pytest.mark.parametrize("loss", ["l1", "huber", "mse"])
def test_the_hand_written_gradient_equals_autograd(loss):
    cfg = DQNConfig(hidden=(7, 5), loss=loss)
    ag = DQNAgent(cfg, np.random.default_rng(1), 2000, limit=5.0)
    net = reference.torch_network(cfg.hidden)
    net.load_state_dict(ag.state_dict())
    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.uniform(-5, 5, (1, 40, 1)))
    y = torch.from_numpy(rng.normal(0.0, 2.0, (1, 40, 10)))  # away from Q: no sign ties
    layers = networks.layers(ag.nets.flat, ag.nets.shapes)
    q, hs = networks.forward(layers, x)
    value, dq = networks.loss_and_grad(loss, q, y)
    grad = networks.backward(layers, hs, dq)[0]
    fn = {"l1": torch.nn.L1Loss(), "huber": torch.nn.SmoothL1Loss(), "mse": torch.nn.MSELoss()}
    ref = fn[loss](net(x[0]), y[0])
    ref.backward()
    assert value.item() == pytest.approx(ref.item(), rel=1e-12)
    auto = torch.cat([p.grad.reshape(-1) for p in net.parameters()])
    np.testing.assert_allclose(grad.numpy(), auto.numpy(), rtol=1e-9, atol=1e-14)


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kind, fields, name",
    [
        ("qlearning", {"alpha": 0.0}, "alpha"),
        ("qlearning", {"alpha": 1.5}, "alpha"),
        ("qlearning", {"gamma": -0.1}, "gamma"),
        ("qlearning", {"gamma": 1.01}, "gamma"),
        ("qlearning", {"update_rule": "sarsa"}, "update_rule"),
        ("dqn", {"alpha": float("nan")}, "alpha"),
        ("dqn", {"loss": "hinge"}, "loss"),
        ("dqn", {"hidden": (0, 20)}, "hidden"),
        ("dqn", {"batch": 2000}, "batch"),
    ],
)
def test_bad_hyperparameters_name_the_field(kind, fields, name):
    with pytest.raises(ConfigError, match=name) as info:
        agents.make_config(kind, **fields)
    assert "allowed" in str(info.value)


def test_unknown_agent_and_field():
    with pytest.raises(ConfigError, match="qlearning, dqn"):
        agents.make_config("sarsa")
    with pytest.raises(ConfigError, match="alpah"):
        agents.make_config("qlearning", alpah=0.5)


# --- the pre-fill, as the authors' notebook ran it (cell 22) -------------------------------
def _prefilled(mode: str):
    e = env_mod.load("gazebo", seed=0)
    ag = DQNAgent(
        DQNConfig(hidden=(40, 40), prefill_mode=mode),
        np.random.default_rng(0),
        2000,
        limit=e.scenario.pitch_limit,
    )
    ag.prefill(e)
    return ag.memory


def test_the_notebooks_prefill_matches_the_printed_memory_in_rewards_and_scale():
    from replication import authors

    printed = authors.prefill()
    m = _prefilled("notebook")
    assert m.size == len(printed) == 1000
    assert set(printed["reward"]) == {1}  # the printed memory: every reward +1
    assert (m.r == 1.0).all() and not m.done.any()
    # raw quaternion y (cell 22's Robot.y_angle, unscaled), as printed: median |s| 0.070;
    # a random walk's spread varies from seed to seed, the scale (x 57) does not
    ours, theirs = np.median(np.abs(m.s)), np.median(np.abs(printed["s"]))
    assert theirs == pytest.approx(0.070, abs=0.001)
    assert 0.2 < ours / theirs < 5.0
    # the pre-fill the notebook meant (scaled readings, -100 and a reset) is not it
    meant = _prefilled("reset")
    assert np.median(np.abs(meant.s)) / theirs > 10.0
