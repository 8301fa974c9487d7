"""The bare physics: what the physics of training costs alone, measured by replaying it.

A training run can record its physics (``train.run_batch(..., record=n)``): each episode's
start state after its reset, the servo target of every physics step and each episode's
final ``qpos`` (:meth:`replication.world.state.WorldState.record_physics`).
:func:`replay` runs exactly that physics and nothing else -- per episode the start state,
per step its target, the Gazebo world's velocity reset where the scenario has one, and
``mj_step`` -- in the compiled loop :func:`replication.world.loops.replay`, so the replay
has no interpreter overhead a training loop could beat. :func:`bare_step_us` is B, the
time of one such step, for the pipeline's physics floor and for ``bench/``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from replication import env, train
from replication.agents import QLearningAgent, QLearningConfig
from replication.world import loops
from replication.world.state import STATE_SPEC


@dataclass
class Recording:
    """The recorded physics of one run: per episode its start state (rows of ``starts``)
    and its steps' servo targets ``trace[offsets[i]:offsets[i + 1]]``; ``ends``: each
    episode's final ``qpos``."""

    scenario: env.Scenario
    starts: np.ndarray
    offsets: np.ndarray
    trace: np.ndarray
    ends: list[np.ndarray]

    @property
    def steps(self) -> int:
        """Physics steps recorded."""
        return int(len(self.trace))


def record(runs: list[train.Run], steps: int) -> list[Recording]:
    """Trains ``runs`` (as one batch) recording each run's first ``steps`` physics steps."""
    results = train.run_batch(runs, record=steps)
    return [Recording(r.scenario, *r.physics_record) for r in results]


def replay(rec: Recording, e: env.BalanceEnvironment | None = None) -> tuple[float, np.ndarray]:
    """Replays a recording on ``e`` (default: a fresh environment of its scenario);
    returns (seconds, the final ``qpos``)."""
    e = e or env.load(rec.scenario, seed=0)
    s = e.state
    t0 = time.perf_counter()
    loops.replay(s.record, s.physics_with(rec.trace), rec.starts, rec.offsets, int(STATE_SPEC))
    return time.perf_counter() - t0, s.data.qpos.copy()


def learner_recording(scenario: str, steps: int = 60_000, seed: int = 0) -> Recording:
    """The physics of the paper's Q-learner (its defaults, ``seed``) in ``scenario``: its
    first ``steps`` physics steps, recorded."""
    sc = env.get(scenario)
    e = env.load(sc, seed=seed)
    e.state.record_physics(steps)
    agent = QLearningAgent(QLearningConfig(), np.random.default_rng(seed), sc.max_iterations)
    episode = 0
    while e.state.world.trace_n < steps:
        agent.run_episode(e, episode, 1500)
        episode += 1
    return Recording(sc, *e.state.recorded())


def bare_step_us(scenario: str = "learnable", steps: int = 60_000, rounds: int = 3) -> float:
    """B: microseconds per bare physics step of a scenario's model, measured now, on the
    physics its Q-learning trains on (:func:`learner_recording`), replayed ``rounds``
    times; the fastest round counts (a floor). About a second."""
    rec = learner_recording(scenario, steps)
    e = env.load(rec.scenario, seed=0)
    return min(replay(rec, e)[0] for _ in range(rounds)) / rec.steps * 1e6
