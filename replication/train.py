"""One training loop for every agent: N episodes on a scenario -> a tidy table + state.

>>> from replication import train
>>> result = train.train("qlearning", scenario="learnable", episodes=100, seed=0)
>>> result.table.head()          # one row per episode
>>> result.state["q"]            # the final Q table (numpy)

Seeding lives in one place, :func:`seed_everything`: the task's initial tilts, the
agent's exploration and replay sampling (numpy ``Generator``s) and torch's initial
weights all derive from ``seed``; the same seed gives a bit-identical table, in one
process or a fresh one.
"""

from __future__ import annotations

import dataclasses
import json
import time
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
    make_config,
)
from replication.scenarios import Scenario, get
from replication.validation import POSITIVE, SEED, ConfigError, OrNone, fail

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


def seed_everything(seed: int) -> tuple[np.random.RandomState, np.random.Generator]:
    """All randomness of a run from one seed: (task RandomState, agent Generator).

    torch's global generator is seeded too (it draws the initial DQN weights), and
    torch runs on one thread (these nets are tiny; threads only add noise).
    """
    ss = np.random.SeedSequence(seed)
    task_seed, agent_seed, torch_seed = ss.generate_state(3)
    torch.manual_seed(int(torch_seed))
    torch.set_num_threads(1)
    return np.random.RandomState(int(task_seed)), np.random.default_rng(int(agent_seed))


def make_agent(cfg, rng: np.random.Generator, scenario: Scenario):
    """The agent for a config, on a scenario."""
    if isinstance(cfg, QLearningConfig):
        return QLearningAgent(cfg, rng, scenario.max_iterations)
    return DQNAgent(cfg, rng, scenario.max_iterations, scenario.pitch_limit)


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


def run(
    cfg: QLearningConfig | DQNConfig,
    scenario: Scenario,
    episodes: int,
    seed: int,
    progress: bool = False,
    stop_after_full: int | None = None,
) -> TrainResult:
    """:func:`train` from resolved, checked objects (a run spec's): no checks repeated.

    The training loop itself: seeds everything from ``seed``, compiles the scenario's
    model and runs ``episodes`` episodes (fewer if the values diverge, or after
    ``stop_after_full`` full-length episodes).
    """
    sc = scenario
    task_random, rng = seed_everything(seed)
    e = env_mod.load(sc, seed=task_random)
    ag = make_agent(cfg, rng, sc)

    rows = np.zeros((episodes, 4), dtype=np.int64)  # return, length, terminated, truncated
    eps = np.full(episodes, np.nan)
    loss = np.full(episodes, np.nan)
    wall = np.zeros(episodes)
    diverged_at = None
    bar = None
    if progress:
        bar = tqdm(total=episodes, desc=f"{cfg.kind} {sc.name} seed {seed}", leave=False)
    n_done = episodes
    n_full = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        length, terminated, truncated = ag.run_episode(e, ep, episodes)
        rows[ep] = (length - 1 if terminated else length, length, terminated, truncated)
        eps[ep] = ag.epsilon
        loss[ep] = ag.loss
        wall[ep] = time.perf_counter() - t0
        if bar is not None:
            bar.update(1)
        if not ag.is_finite():
            diverged_at = ep
            n_done = ep + 1
            break
        n_full += truncated
        if stop_after_full is not None and n_full >= stop_after_full:
            n_done = ep + 1
            break
    if bar is not None:
        bar.close()
    table = pd.DataFrame(
        {
            "episode": np.arange(n_done),
            "return": rows[:n_done, 0],
            "length": rows[:n_done, 1],
            "terminated": rows[:n_done, 2].astype(bool),
            "truncated": rows[:n_done, 3].astype(bool),
            "epsilon": eps[:n_done],
            "loss": loss[:n_done],
            "diverged": np.arange(n_done) == (diverged_at if diverged_at is not None else -1),
            "wall_time_s": wall[:n_done],
        }
    )
    return TrainResult(table, ag.state_dict(), cfg, sc, seed, diverged_at, ag)
