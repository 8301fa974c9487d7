"""One training loop for every agent: N episodes on a scenario -> a tidy table + state.

>>> from replication import train
>>> result = train.train("qlearning", scenario="learnable", episodes=100, seed=0)
>>> result.table.head()          # one row per episode
>>> result.state["q"]            # the final Q table (numpy)

Seeding lives in one place, :func:`seed_everything`: the task's initial tilts, the
agent's exploration and replay sampling (numpy ``Generator``s) and the initial weights
(the run's own ``torch.Generator``) all derive from ``seed``; the same seed gives a
bit-identical table, in one process or a fresh one, alone or in a batch of runs
trained together (:func:`run_batch`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from replication import env as env_mod
from replication.agents import (
    DQNAgent,
    DQNConfig,
    LearnerConfig,
    QLearningAgent,
    QLearningConfig,
    batch_key,
    make_config,
)
from replication.learners import dqn as dqn_mod
from replication.validation import POSITIVE, SEED, ConfigError, OrNone, fail
from replication.world.scenarios import Scenario, get

COLUMNS = (
    "episode",
    "return",
    "length",
    "terminated",
    "truncated",
    "epsilon",
    "loss",
    "diverged",
    "wall_time_s",
)


@dataclass
class TrainResult:
    """A training run: per-episode table, final agent state, and what produced them."""

    table: pd.DataFrame
    """One row per episode: see :data:`COLUMNS`."""
    state: dict
    """Final agent state: numpy arrays (Q-learning) or a torch state dict (DQN)."""
    config: QLearningConfig | DQNConfig
    scenario: Scenario
    seed: int
    diverged_at: int | None
    """Episode at which values became non-finite (training stopped there), else None."""
    agent: object = dataclasses.field(repr=False, default=None)
    physics_steps: int = 0
    """MuJoCo steps the run simulated (every reset, wait and iteration, counted from
    the physics' own clock: :meth:`replication.env.Physics.steps_taken`)."""
    physics_record: tuple | None = dataclasses.field(repr=False, default=None)
    """With ``record=`` (:func:`run_batch`): the recorded physics of the run's first
    physics steps (:meth:`replication.world.state.WorldState.recorded`)."""

    @property
    def kind(self) -> str:
        """``qlearning`` or ``dqn``."""
        return self.config.kind

    def policy(self):
        """The trained agent's greedy policy (controllers' call shape)."""
        return self.agent.policy()

    def save(self, directory: str | Path) -> None:
        """Writes ``episodes.parquet``, ``state.npz``/``state.pt`` and ``meta.json``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.table.to_parquet(d / "episodes.parquet", index=False)
        if self.kind == "dqn":
            torch.save(self.state, d / "state.pt")
        else:
            np.savez(d / "state.npz", **self.state)
        (d / "meta.json").write_text(json.dumps(self.meta(), indent=2, sort_keys=True))

    def meta(self) -> dict:
        """JSON-safe description of the run."""
        return {
            "kind": self.kind,
            "config": dataclasses.asdict(self.config),
            "scenario": self.scenario.to_dict(),
            "seed": self.seed,
            "diverged_at": self.diverged_at,
        }


def load_state(path: str | Path) -> dict:
    """Loads a saved agent state safely (npz without pickle, torch weights_only)."""
    p = Path(path)
    if p.suffix == ".pt":
        return torch.load(p, weights_only=True)
    with np.load(p, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def seed_everything(
    seed: int,
) -> tuple[np.random.RandomState, np.random.Generator, torch.Generator]:
    """All randomness of a run from one seed: (task RandomState, agent Generator, torch
    Generator).

    The torch generator is the run's own and draws its initial DQN weights, so a run's
    numbers do not depend on what else its process computes (other runs of a batch,
    other threads); torch's global generator is not used. torch runs on one thread
    (these nets are tiny; threads only add noise).
    """
    ss = np.random.SeedSequence(seed)
    task_seed, agent_seed, torch_seed = ss.generate_state(3)
    torch.set_num_threads(1)
    return (
        np.random.RandomState(int(task_seed)),
        np.random.default_rng(int(agent_seed)),
        torch.Generator().manual_seed(int(torch_seed)),
    )


def make_agent(cfg, rng: np.random.Generator, scenario: Scenario, generator=None):
    """The agent for a config, on a scenario (``generator``: the DQN's initial weights)."""
    if isinstance(cfg, QLearningConfig):
        return QLearningAgent(cfg, rng, scenario.max_iterations)
    return DQNAgent(cfg, rng, scenario.max_iterations, scenario.pitch_limit, generator)


def group_key(cfg: QLearningConfig | DQNConfig) -> tuple:
    """Runs with equal keys can train in lockstep as one batch (:func:`run_batch`): all
    Q-learning runs, and DQN runs of one :func:`replication.agents.batch_key`."""
    return (cfg.kind,) if isinstance(cfg, QLearningConfig) else (cfg.kind, *batch_key(cfg))


def train(
    agent: str | QLearningConfig | DQNConfig = "qlearning",
    scenario: str | Scenario = "learnable",
    episodes: int = 1500,
    seed: int = 0,
    progress: bool = False,
    stop_after_full: int | None = None,
    **agent_fields,
) -> TrainResult:
    """Trains one agent for ``episodes`` episodes on ``scenario`` from ``seed``.

    Args:
        agent: ``qlearning``, ``dqn`` or a config object.
        scenario: a registered scenario name or a :class:`Scenario`.
        episodes: number of training episodes (paper: 1500).
        seed: the run's only seed.
        progress: show a tqdm bar.
        stop_after_full: stop early once this many full-length episodes were run (for
            learning checks; ``None`` runs all episodes).
        **agent_fields: config fields by name when ``agent`` is a name (e.g. ``alpha=0.7``).

    Every argument is checked before anything is compiled or simulated; objects already
    resolved (a config, a :class:`Scenario`) are used as they are (they checked themselves).
    """
    if isinstance(agent, str):
        cfg = make_config(agent, **agent_fields)
    elif isinstance(agent, LearnerConfig) and not agent_fields:
        cfg = agent
    elif isinstance(agent, LearnerConfig):
        raise ConfigError("pass config fields either in the config or by name, not both")
    else:
        fail(ConfigError, "agent", agent, "'qlearning', 'dqn' or a config", "argument")
    POSITIVE.check("episodes", episodes, ConfigError, "argument")
    SEED.check("seed", seed, ConfigError, "argument")
    OrNone(POSITIVE).check("stop_after_full", stop_after_full, ConfigError, "argument")
    sc = scenario if isinstance(scenario, Scenario) else get(scenario)
    return run(cfg, sc, int(episodes), int(seed), progress, stop_after_full)


@dataclass(frozen=True)
class Run:
    """One run of the loop from resolved, checked objects (a run spec's)."""

    config: QLearningConfig | DQNConfig
    scenario: Scenario
    episodes: int
    seed: int
    stop_after_full: int | None = None
    """Stop once this many full-length episodes were run (None: all episodes)."""


def run(
    cfg: QLearningConfig | DQNConfig,
    scenario: Scenario,
    episodes: int,
    seed: int,
    progress: bool = False,
    stop_after_full: int | None = None,
) -> TrainResult:
    """:func:`train` from resolved, checked objects (a run spec's): no checks repeated.

    A batch of one run (:func:`run_batch`): the same loop, so a run alone and the same
    run inside any batch give the same table and state, bit for bit.
    """
    return run_batch([Run(cfg, scenario, episodes, seed, stop_after_full)], progress)[0]


class _Training:
    """One run inside the loop: its environment, agent and per-episode arrays."""

    def __init__(self, r: Run, record: int | None = None):
        task_random, rng, generator = seed_everything(r.seed)
        self.spec = r
        self.env = env_mod.load(r.scenario, seed=task_random)
        if record:
            self.env.state.record_physics(record)
        self.agent = make_agent(r.config, rng, r.scenario, generator)
        n = r.episodes
        self.rows = np.zeros((n, 4), dtype=np.int64)  # return, length, terminated, truncated
        self.eps = np.full(n, np.nan)
        self.loss = np.full(n, np.nan)
        self.wall = np.zeros(n)
        self.elapsed = 0.0
        self.n_done = n
        self.n_full = 0
        self.diverged_at: int | None = None
        self.outcome = (0, False, False)

    def record(self, ep: int) -> bool:
        """Stores episode ``ep``'s row; True once the run is finished."""
        length, terminated, truncated = self.outcome
        ag = self.agent
        self.rows[ep] = (length - 1 if terminated else length, length, terminated, truncated)
        self.eps[ep] = ag.epsilon
        self.loss[ep] = ag.loss
        self.wall[ep] = self.elapsed
        if not ag.is_finite():
            self.diverged_at = ep
            self.n_done = ep + 1
            return True
        self.n_full += truncated
        stop = self.spec.stop_after_full
        if stop is not None and self.n_full >= stop:
            self.n_done = ep + 1
            return True
        return ep + 1 >= self.spec.episodes

    def result(self) -> TrainResult:
        n, r = self.n_done, self.spec
        table = pd.DataFrame(
            {
                "episode": np.arange(n),
                "return": self.rows[:n, 0],
                "length": self.rows[:n, 1],
                "terminated": self.rows[:n, 2].astype(bool),
                "truncated": self.rows[:n, 3].astype(bool),
                "epsilon": self.eps[:n],
                "loss": self.loss[:n],
                "diverged": np.arange(n) == (-1 if self.diverged_at is None else self.diverged_at),
                "wall_time_s": self.wall[:n],
            }
        )
        ag = self.agent
        steps = self.env.physics.steps_taken()
        recorded = self.env.state.recorded() if self.env.state.trace.size else None
        return TrainResult(
            table,
            ag.state_dict(),
            r.config,
            r.scenario,
            r.seed,
            self.diverged_at,
            ag,
            steps,
            recorded,
        )


def run_batch(
    runs: Sequence[Run], progress: bool = False, record: int | None = None
) -> list[TrainResult]:
    """Trains ``runs`` in this process, in lockstep, episode by episode; results in order.

    Runs of one :func:`group_key` advance together: each simulates its episode with its
    own environment, agent and random streams, then the DQN runs' end-of-episode
    updates are one batched computation (:class:`replication.learners.networks.StackedNetworks`). A run
    leaves the batch when its episodes end (or it diverges, or reaches
    ``stop_after_full``). Its table's ``wall_time_s`` is its own time plus its share of
    the batched updates, so the runs' times add up to the batch's. Groups run one after
    the other.

    A run's numbers do not depend on the batch: everything a run draws comes from its
    seed (:func:`seed_everything`) and the batched computation acts on each run's slice
    alone (``tests/test_batch.py``). ``record``: each run records the physics of its first
    ``record`` physics steps (:attr:`TrainResult.physics_record`; :mod:`replication.speed`
    replays it).
    """
    runs = list(runs)
    results: list[TrainResult | None] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}
    for i, r in enumerate(runs):
        groups.setdefault(group_key(r.config), []).append(i)
    bar = None
    if progress:
        label = f"{runs[0].config.kind} {runs[0].scenario.name} seed {runs[0].seed}"
        if len(runs) > 1:
            label += f" (+{len(runs) - 1} runs)"
        bar = tqdm(total=sum(r.episodes for r in runs), desc=label, leave=False)
    try:
        for idx in groups.values():
            for i, t in zip(idx, _lockstep([runs[i] for i in idx], bar, record), strict=True):
                results[i] = t.result()
    finally:
        if bar is not None:
            bar.close()
    return results


def _lockstep(runs: Sequence[Run], bar, record: int | None = None) -> list[_Training]:
    """The loop itself, for runs of one group."""
    trainings = [_Training(r, record) for r in runs]
    dqn = isinstance(runs[0].config, DQNConfig)
    if dqn:
        dqn_mod.join([t.agent for t in trainings])
    active = list(trainings)
    ep = 0
    while active:
        for t in active:
            t0 = time.perf_counter()
            ag = t.agent
            t.outcome = (ag.simulate if dqn else ag.run_episode)(t.env, ep, t.spec.episodes)
            t.elapsed += time.perf_counter() - t0
        if dqn:
            t0 = time.perf_counter()
            dqn_mod.end_episode([t.agent for t in active], ep)
            share = (time.perf_counter() - t0) / len(active)
            for t in active:
                t.elapsed += share
        finished = [t for t in active if t.record(ep)]
        if bar is not None:
            bar.update(len(active))
        if finished:
            if dqn:
                dqn_mod.leave([t.agent for t in active], [t.agent for t in finished])
            active = [t for t in active if t not in finished]
        ep += 1
    return trainings
