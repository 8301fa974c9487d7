"""The learners against numbers worked by hand."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from replication import agents
from replication.agents import (
    ConfigError,
    Discretiser,
    DQNAgent,
    DQNConfig,
    Exploration,
    QLearningAgent,
    QLearningConfig,
)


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


class ScriptedEnv:
    """Returns a scripted sequence of readings; leaves the limit at |x| >= 5."""

    def __init__(self, readings, cap=2000):
        self.readings = list(readings)
        self.scenario = SimpleNamespace(max_iterations=cap)
        self.commands = []

    def pitch_rate(self):
        return 0.0

    def reset_reading(self):
        self.i = 0
        return self.readings[0]

    def advance(self, v):
        self.commands.append(v)
        self.i += 1
        x = self.readings[self.i]
        out = abs(x) >= 5.0
        return x, out, (not out) and self.i >= self.scenario.max_iterations


def test_episode_loop_equals_step_by_step_updates():
    readings = [0.5, 1.5, -2.5, 6.0]  # states 10, 11, 7, then out
    fast = qagent(alpha=0.7, exploration=Exploration(start=0.0))
    slow = qagent(alpha=0.7, exploration=Exploration(start=0.0))
    e = ScriptedEnv(readings)
    length, terminated, truncated = fast.run_episode(e, 0, 1)
    assert (length, terminated, truncated) == (3, True, False)
    a = [slow.pi[10]]
    slow.update(10, a[0], 1.0, 11)
    a.append(slow.pi[11])
    slow.update(11, a[1], 1.0, 7)
    a.append(slow.pi[7])
    slow.update(7, a[2], -100.0, None)
    assert fast.q == slow.q
    assert e.commands == [agents.PAPER_ACTIONS[i] for i in a]


@pytest.mark.parametrize("rate_edges", [(), (-10.0, 0.0, 10.0)])
def test_long_episode_with_revisits_and_truncation_equals_step_by_step(rate_edges):
    # states revisit (bins 10, 11, 10, 9, 10, ...) and the cap (8) truncates the episode
    readings = [0.5, 1.2, 0.7, -0.3, 0.2, 1.9, 0.4, -0.8, 0.1, 0.9]
    cfg = dict(alpha=0.65, rate_edges=rate_edges, exploration=Exploration(start=0.0))
    fast, slow = qagent(**cfg), qagent(**cfg)
    e = ScriptedEnv(readings, cap=8)
    assert fast.run_episode(e, 0, 1) == (8, False, True)
    d = slow.disc
    s = d(readings[0])
    for x in readings[1:9]:
        a = slow.pi[s]
        slow.update(s, a, 1.0, d(x))  # truncation bootstraps: it is not a terminal state
        s = d(x)
    assert fast.q == slow.q and fast.pi == slow.pi


def test_the_fast_pitch_only_loop_equals_the_general_loop():
    # the paper's state and Watkins' rule take the specialised loop; the general one is
    # the reference (same draws, same updates, bit for bit) on the real environment
    from replication import env as env_mod

    fast, slow = qagent(alpha=0.7), qagent(alpha=0.7)
    e1, e2 = (env_mod.load("learnable", seed=3, max_iterations=300) for _ in range(2))
    for ep in range(40):
        assert fast._episode_pitch_only(e1, ep, 40) == slow._episode_general(e2, ep, 40)
    assert fast.q == slow.q and fast.pi == slow.pi and fast.epsilon == slow.epsilon


def test_dqn_stores_algorithm_2s_transitions():
    cfg = DQNConfig(prefill=0, updates_per_episode=0, exploration=Exploration(start=1.0))
    ag = DQNAgent(cfg, np.random.default_rng(0), 2000, limit=5.0)
    e = ScriptedEnv([0.5, 1.5, -2.5, 6.0])
    assert ag.run_episode(e, 0, 1) == (3, True, False)
    acts = [agents.PAPER_ACTIONS.index(v) for v in e.commands]
    m = ag.memory
    assert m.size == 3
    assert m.s[:3].tolist() == [0.5, 1.5, -2.5] and m.s2[:3].tolist() == [1.5, -2.5, 6.0]
    assert m.r[:3].tolist() == [1.0, 1.0, -100.0] and m.done[:3].tolist() == [False, False, True]
    assert m.a[:3].tolist() == acts


def test_target_met_means_no_penalty():
    # Algorithm 1: leaving the limit after the total reward exceeded Target: no update.
    ag = qagent(target=1.0, exploration=Exploration(start=0.0))
    a0 = ag.pi[10]
    ag.run_episode(ScriptedEnv([0.5, 0.6, 0.7, 6.0]), 0, 1)
    assert min(min(row) for row in ag.q) >= 0.0  # no -100 anywhere
    assert ag.q[10][a0] > 0.0


def test_authors_epsilon_decays_per_random_action():
    ag = qagent(exploration=Exploration(schedule="authors", start=1.0, decay=0.999))
    ag.run_episode(ScriptedEnv([0.5, 0.6, 0.7, 0.8, 6.0]), 0, 1)  # 4 random actions
    assert ag.epsilon == pytest.approx(0.999**4)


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


def test_greedy_segments_equal_the_numpy_forward():
    torch.manual_seed(3)
    net = agents.QNetwork((20, 20), 10).double()
    w = agents.numpy_weights(net)
    cuts, acts = agents.greedy_segments(w, -5.0, 5.0)
    xs = np.random.default_rng(0).uniform(-5.0, 5.0, 100_000)
    ref = np.argmax(agents.numpy_forward(w, xs), axis=1)
    got = np.array([acts[np.searchsorted(cuts, x, side="right")] for x in xs])
    bad = np.flatnonzero(ref != got)
    if len(bad):  # only at rounding distance of a cut
        dist = np.min(np.abs(xs[bad, None] - np.array(cuts)[None, :]), axis=1)
        assert dist.max() < 1e-9
    # and the numpy forward equals torch's
    with torch.no_grad():
        tq = net(torch.from_numpy(xs[:100, None])).numpy()
    np.testing.assert_allclose(agents.numpy_forward(w, xs[:100]), tq, rtol=1e-12, atol=1e-12)


def test_keras_fit_splits_the_batch_into_steps_of_32():
    ag = DQNAgent(DQNConfig(prefill=0), np.random.default_rng(0), 2000, limit=5.0)
    for i in range(100):
        ag.memory.add(0.01 * i, i % 10, 1.0, 0.0, False)
    ag.train_step()
    assert ag.adam_steps == 4  # 32 + 32 + 32 + 4
    assert ag.steps == 1 and np.isfinite(ag.loss)


def test_the_network_round_trips_through_qnetworks_state_dict():
    ag = DQNAgent(DQNConfig(hidden=(6, 5)), np.random.default_rng(0), 2000, limit=5.0)
    net = agents.QNetwork((6, 5), 10).double()
    net.load_state_dict(ag.state_dict())
    xs = torch.linspace(-5.0, 5.0, 101, dtype=torch.float64).unsqueeze(1)
    w = ag.batch.numpy_weights(ag.row)
    with torch.no_grad():
        np.testing.assert_allclose(net(xs).numpy(), agents.numpy_forward(w, xs.numpy().ravel()))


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
    net = agents.QNetwork(cfg.hidden, 10).double()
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
        ag.train_step()
        assert ag.loss == pytest.approx(np.mean(losses), rel=1e-9)
        for k, v in net.state_dict().items():
            np.testing.assert_allclose(ag.state_dict()[k].numpy(), v.numpy(), rtol=1e-9, atol=1e-12)
    assert ag.adam_steps == 6


@pytest.mark.parametrize("loss", ["l1", "huber", "mse"])
def test_the_hand_written_gradient_equals_autograd(loss):
    cfg = DQNConfig(hidden=(7, 5), loss=loss)
    ag = DQNAgent(cfg, np.random.default_rng(1), 2000, limit=5.0)
    net = agents.QNetwork(cfg.hidden, 10).double()
    net.load_state_dict(ag.state_dict())
    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.uniform(-5, 5, (1, 40, 1)))
    y = torch.from_numpy(rng.normal(0.0, 2.0, (1, 40, 10)))  # away from Q: no sign ties
    layers = agents._layers(ag.batch.flat, ag.batch.shapes)
    q, hs = agents._forward(layers, x)
    value, dq = agents._loss_and_grad(loss, q, y)
    grad = agents._backward(layers, hs, dq)[0]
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
