"""Trained agents that ship: a run's final state and its settings, one directory per seed.

The headline runs' agents are written into ``results/trained/`` by the notebooks
(:func:`replication.runs.trained.save_trained`, which copies a finished run's state from
the run store) and committed with the results::

    results/trained/<name>/seed-<n>/
        state.npz | state.pt   Q table and policy table (numpy, no pickle) or the DQN's
                               torch state dict (``torch.load(weights_only=True)``)
        config.json            the agent config, the scenario name and overrides, the
                               episodes and seed, and the state file's SHA-256

:func:`load_trained` returns the greedy policy in the controllers' call shape
(:class:`replication.rollout.Policy`); :mod:`replication.agents` re-exports it::

    >>> from replication.agents import load_trained
    >>> policy = load_trained("dqn-2x40", seed=0)
    >>> trained_config("dqn-2x40", seed=0)["scenario"]    # where it was trained
    'gazebo'

A state file whose SHA-256 is not the one ``config.json`` records is refused, so is a
name or seed that is not there (the message lists what is).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from replication import files, paths
from replication.learners.common import Exploration
from replication.learners.dqn import DQNConfig, GreedyDQN
from replication.learners.qlearning import GreedyQTable, QLearningConfig
from replication.validation import SEED, ReplicationError, fail

#: The trained agents' directory under the results root (``paths.results() / TRAINED``).
TRAINED = "trained"
#: The settings file of one trained agent.
CONFIG_FILE = "config.json"
#: The state file of each agent kind.
STATE_FILES = {"qlearning": "state.npz", "dqn": "state.pt"}
#: Version of the ``config.json`` layout.
TRAINED_FORMAT = 1
#: What a trained agent's name may be: it is a directory name.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
_CONFIGS = {"qlearning": QLearningConfig, "dqn": DQNConfig}


class TrainedAgentError(ReplicationError):
    """A trained agent that is not there, or whose files are not the ones written."""

    what = "trained agent field"


def trained_root(root: str | Path | None = None) -> Path:
    """The trained agents' directory: ``root``, else ``<results>/trained``."""
    return Path(root) if root is not None else paths.results() / TRAINED


def agent_dir(name: str, seed: int, root: str | Path | None = None) -> Path:
    """The directory of one trained agent (whether or not it exists)."""
    return trained_root(root) / name / f"seed-{seed}"


def names(root: str | Path | None = None) -> list[str]:
    """The names of the trained agents in ``root`` (those with at least one seed)."""
    r = trained_root(root)
    if not r.is_dir():
        return []
    return sorted(d.name for d in r.iterdir() if NAME.fullmatch(d.name) and seeds(d.name, root))


def seeds(name: str, root: str | Path | None = None) -> list[int]:
    """The seeds of one trained agent, in order."""
    d = trained_root(root) / name
    if not d.is_dir():
        return []
    found = [p.name.removeprefix("seed-") for p in d.iterdir() if (p / CONFIG_FILE).is_file()]
    return sorted(int(s) for s in found if s.isdigit())


def _checked_dir(name: Any, seed: Any, root: str | Path | None) -> Path:
    """The agent's directory, or TrainedAgentError naming the field and what is there."""
    available = names(root)
    if not isinstance(name, str) or name not in available:
        allowed = ", ".join(available) or f"none ({trained_root(root)} holds no agents)"
        fail(TrainedAgentError, "name", name, allowed)
    have = seeds(name, root)
    if not SEED.accepts(seed) or int(seed) not in have:
        fail(TrainedAgentError, "seed", seed, ", ".join(map(str, have)), where=f"{name}: ")
    return agent_dir(name, int(seed), root)


def trained_config(name: str, seed: int = 0, root: str | Path | None = None) -> dict:
    """The ``config.json`` of one trained agent (kind, agent, scenario, overrides, ...)."""
    path = _checked_dir(name, seed, root) / CONFIG_FILE
    try:
        record = json.loads(path.read_bytes())
    except (OSError, ValueError) as err:
        raise TrainedAgentError(f"{path} is unreadable ({type(err).__name__})") from None
    wanted = {"kind", "agent", "state_file", "sha256"}
    if not isinstance(record, dict) or not wanted <= set(record) or record["kind"] not in _CONFIGS:
        raise TrainedAgentError(f"{path} is not a trained agent's config (needs {sorted(wanted)})")
    return record


def agent_config(kind: str, fields: dict) -> QLearningConfig | DQNConfig:
    """An agent config from its ``dataclasses.asdict`` form (lists back to tuples)."""
    plain = dict(fields)
    if isinstance(plain.get("exploration"), dict):
        plain["exploration"] = Exploration(**plain["exploration"])
    for k, v in plain.items():
        if isinstance(v, list):
            plain[k] = tuple(v)
    return _CONFIGS[kind](**plain)


def _state(data: bytes, kind: str) -> dict:
    """The state from its file's bytes (npz without pickle; torch weights only)."""
    if kind == "dqn":
        return torch.load(io.BytesIO(data), weights_only=True)
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def load_trained(name: str, seed: int = 0, root: str | Path | None = None):
    """The greedy policy of a shipped agent, in the controllers' call shape.

    A Q-learning agent is its Q table with the policy table it trained with
    (:class:`~replication.learners.qlearning.GreedyQTable`; ties as in training), a DQN
    its network (:class:`~replication.learners.dqn.GreedyDQN`). Roll it out in the
    scenario it was trained in (:func:`trained_config`).

    Args:
        name: e.g. ``qlearning-a0.7``, ``qlearning-a0.8``, ``dqn-2x40``, ``dqn-2x20``.
        seed: the training run's seed.
        root: the trained agents' directory (default ``results/trained``).

    Raises:
        TrainedAgentError: a name or seed that is not there (naming what is), an
            unreadable ``config.json``, or a state file whose SHA-256 does not match.
    """
    record = trained_config(name, seed, root)
    path = agent_dir(name, int(seed), root) / record["state_file"]
    try:
        data = path.read_bytes()
    except OSError as err:
        raise TrainedAgentError(f"{path} is unreadable ({err.strerror})") from None
    if hashlib.sha256(data).hexdigest() != record["sha256"]:
        raise TrainedAgentError(
            f"{path} does not match the SHA-256 in its {CONFIG_FILE} (changed since it was "
            "written); write it again with save_trained"
        )
    kind = record["kind"]
    try:
        cfg = agent_config(kind, record["agent"])
        state = _state(data, kind)
    except (TypeError, ValueError, KeyError) as err:
        raise TrainedAgentError(f"{name} seed {seed}: {err}") from None
    policy = GreedyDQN(cfg, state) if kind == "dqn" else GreedyQTable(cfg, state["q"], state["pi"])
    policy.name = f"{policy.name} seed {seed}"
    return policy


def write_trained(
    name: str, config: QLearningConfig | DQNConfig, state: bytes, record: dict, root=None
) -> Path:
    """Writes one trained agent's directory atomically; returns it.

    The directory is written under a temporary name and renamed into place (a previous
    copy is moved aside first, then removed), so it is complete or absent.

    Args:
        name: the agent's name (a directory name: letters, digits, ``.``, ``_``, ``-``).
        config: the agent config (stored as its fields).
        state: the bytes of the state file, as the run store holds them.
        record: the rest of ``config.json``: at least ``seed``.
        root: the trained agents' directory (default ``results/trained``).
    """
    if not isinstance(name, str) or not NAME.fullmatch(name):
        fail(TrainedAgentError, "name", name, "letters, digits, '.', '_' and '-', not first")
    SEED.check("seed", record.get("seed"), TrainedAgentError)
    state_file = STATE_FILES[config.kind]
    body = {
        **record,
        "format": TRAINED_FORMAT,
        "name": name,
        "kind": config.kind,
        "agent": dataclasses.asdict(config),
        "state_file": state_file,
        "sha256": hashlib.sha256(state).hexdigest(),
        "size": len(state),
    }
    text = json.dumps(body, indent=2, sort_keys=True) + "\n"
    final = agent_dir(name, record["seed"], root)
    _write_dir(final, {state_file: state, CONFIG_FILE: text.encode()})
    return final


@contextlib.contextmanager
def atomic_dir(final: str | Path) -> Iterator[Path]:
    """Yields a fresh temporary directory beside ``final``; when the block ends, renames
    it onto ``final`` (a previous ``final`` is moved aside, then removed). If the block
    raises, the temporary directory is removed and ``final`` left as it was."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / files.temp_name(final.name)
    old = final.parent / files.temp_name(final.name)
    try:
        tmp.mkdir()
        yield tmp
        for p in tmp.iterdir():
            files.fsync(p)
        if final.exists():
            os.rename(final, old)
        os.rename(tmp, final)
        files.fsync(final.parent)
    finally:
        files.remove(tmp)
        files.remove(old)


def _write_dir(final: Path, contents: dict[str, bytes]) -> None:
    """``final`` holding exactly ``contents`` (:func:`atomic_dir`)."""
    with atomic_dir(final) as tmp:
        for fname, data in contents.items():
            (tmp / fname).write_bytes(data)
