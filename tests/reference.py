"""Readable, slow restatements of the learners' episodes, for tests only: Algorithm 1 and
Algorithm 2 step by step through the environment's public ``advance`` and the agents'
public ``update``/``memory``, drawing the exploration numbers as the loops do (64
uniforms, then 64 random actions, from the agent's generator, as an episode needs them).
The compiled loops (``replication.world.loops``) must give these numbers bit for bit."""

from __future__ import annotations

from replication.agents import RANDOM_CHUNK


class Draws:
    """epsilon-greedy's random side, as the loops draw it."""

    def __init__(self, agent, episode: int, episodes: int):
        ex = agent.cfg.exploration
        self.rng, self.n = agent.rng, len(agent.cfg.actions)
        self.eps = ex.episode_start(episode, episodes, agent.epsilon)
        self.shrink = ex.per_random_action
        self.u, self.a, self.k = [], [], RANDOM_CHUNK

    def pick(self) -> int:
        if self.k == RANDOM_CHUNK:
            self.u = self.rng.random(RANDOM_CHUNK).tolist()
            self.a = self.rng.integers(0, self.n, RANDOM_CHUNK).tolist()
            self.k = 0
        u, a = self.u[self.k], self.a[self.k]
        self.k += 1
        if u <= self.eps:
            self.eps *= self.shrink
            return a
        return -1


def q_episode(agent, e, episode: int, episodes: int, commands: list | None = None):
    """One episode of Algorithm 1; returns (length, terminated, truncated)."""
    cfg, draws = agent.cfg, Draws(agent, episode, episodes)
    x = e.reset_reading()
    s = agent.disc(x, e.pitch_rate())
    out = truncated = False
    for length in range(1, e.scenario.max_iterations + 1):
        a = draws.pick()
        a = agent.pi[s] if a < 0 else a
        if commands is not None:
            commands.append(cfg.actions[a])
        x, out, truncated = e.advance(cfg.actions[a], training=True)
        if out:
            if length - 1 <= agent.goal_return:  # the total reward so far
                agent.update(s, a, cfg.penalty, None)
            break
        s2 = agent.disc(x, e.pitch_rate())
        agent.update(s, a, 1.0, s2)
        s = s2
        if truncated:
            break
    e.state.end_episode()  # the authors' loop ends an episode with physics paused
    agent.epsilon = draws.eps
    return length, out, truncated


def dqn_episode(agent, e, episode: int, episodes: int):
    """One episode of Algorithm 2 without its end-of-episode update."""
    cfg = agent.cfg
    if episode == 0 and cfg.prefill:
        agent.prefill(e)
    draws = Draws(agent, episode, episodes)
    x = e.reset_reading()
    out = truncated = False
    for length in range(1, e.scenario.max_iterations + 1):
        a = draws.pick()
        network = a < 0
        a = agent.greedy(x) if network else a
        x2, out, truncated = e.advance(cfg.actions[a], network=network, training=True)
        if out:
            if length - 1 <= agent.goal_return:
                agent.memory.add(x, a, cfg.penalty, x2, True)
            break
        agent.memory.add(x, a, 1.0, x2, False)
        x = x2
        if cfg.updates_per_step:
            agent.update(cfg.updates_per_step)
        if truncated:
            break
    e.state.end_episode()
    agent.epsilon = draws.eps
    return length, out, truncated


def torch_network(hidden: tuple[int, ...], n_actions: int = 10):
    """An independent torch network of the saved form (``net.0.weight``, ...): pitch in,
    ReLU hidden layers, linear Q values out (float64), for checks against autograd."""
    from torch import nn

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            layers, width = [], 1
            for h in hidden:
                layers += [nn.Linear(width, h), nn.ReLU()]
                width = h
            layers.append(nn.Linear(width, n_actions))
            self.net = nn.Sequential(*layers)

        def forward(self, x):
            return self.net(x)

    return Net().double()
