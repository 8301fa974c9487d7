"""Run specifications: one training run, resolved once, and its key.

A *run* is one call of the training loop: an agent config, a scenario, a number of
episodes and a seed (:class:`RunSpec`). A spec holds the *resolved* objects -- the frozen
agent config and the frozen :class:`~replication.world.scenarios.Scenario`, built and checked
once when the spec is made -- and, for labels and table columns, the scenario's registry
name, its overrides and the agent fields named explicitly.

Its *key* is 12 hex digits of the SHA-256 of the canonical JSON of :attr:`RunSpec.config`:
every agent field and every scenario field (defaults included), the episodes, the seed
and the code version of the modules that decide a run's numbers
(:mod:`replication.runs.code_version`). Changing a parameter, a default or a line of that
code changes exactly the keys it affects; rewording a docstring changes none.

>>> specs = grid("qlearning", scenario="learnable", seeds=[0, 1], episodes=1500,
...              vary={"alpha": [0.7, 0.8]}, gamma=0.999)

Plain data (:meth:`RunSpec.to_dict` / :meth:`RunSpec.from_dict`) is used only where a
spec leaves the process: worker processes, Dask, and ``spec.json`` in the run store.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from replication.agents import AGENTS, DQNConfig, QLearningConfig, make_config
from replication.runs.code_version import CODE_VERSION
from replication.train import COLUMNS
from replication.validation import (
    POSITIVE,
    SEED,
    SEEDS,
    Choice,
    ReplicationError,
    SweepError,
    fail,
)
from replication.world import scenarios
from replication.world.scenarios import Scenario

#: The per-episode columns of a run's table (defined by the training loop); config
#: columns that would collide with them are prefixed ``agent_``.
EPISODE_COLUMNS = COLUMNS
#: Bumped when the meaning of a stored run changes without any config field changing.
FORMAT_VERSION = 1


def _jsonable(value: Any) -> Any:
    """Config objects to dicts, tuples to lists, numpy scalars to Python, recursively."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _hashable(value: Any) -> Any:
    """Lists to tuples, numpy scalars to Python (an override value kept in a frozen spec)."""
    if isinstance(value, (list, tuple)):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace: the same config always gives the same string."""
    return json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)


def _short(v: Any) -> str:
    if isinstance(v, tuple):
        return (
            "x".join(map(_short, v))
            if all(isinstance(x, (int, float)) for x in v)
            else canonical_json(v)
        )
    if isinstance(v, float):
        return f"{v:g}"
    if dataclasses.is_dataclass(v):
        return canonical_json(v)
    return str(v)


def _label(kind, fields: Mapping, scenario: str, overrides: Mapping, episodes, seed) -> str:
    agent = " ".join(f"{k}={_short(_hashable(v))}" for k, v in sorted(fields.items()))
    over = ",".join(f"{k}={_short(_hashable(v))}" for k, v in sorted(overrides.items()))
    sc = scenario + (f"[{over}]" if over else "")
    return f"{kind} {agent} {sc} ep={episodes} seed={seed}".replace("  ", " ")


def _resolve(
    kind: str,
    fields: Mapping[str, Any],
    scenario: str | Scenario,
    overrides: Mapping[str, Any],
    label: str,
) -> tuple[QLearningConfig | DQNConfig, Scenario]:
    """(agent config, scenario), every error as a :class:`SweepError` naming the run."""
    try:
        Choice(tuple(AGENTS)).check("kind", kind, SweepError)
        return make_config(kind, **fields), scenarios.get(scenario, **overrides)
    except (ReplicationError, TypeError) as err:
        raise SweepError(f"run {label}: {err}") from None


@dataclass(frozen=True)
class RunSpec:
    """One training run, resolved. Build with :meth:`make` (or :func:`grid`)."""

    agent: QLearningConfig | DQNConfig
    """The resolved agent config (every field, defaults included)."""
    scenario: Scenario
    """The resolved scenario (overrides applied)."""
    episodes: int = 1500
    """Training episodes (paper: 1500)."""
    seed: int = 0
    """The run's only seed."""
    scenario_name: str = ""
    """The registry name the scenario came from (default: the scenario's own name)."""
    overrides: tuple[tuple[str, Any], ...] = ()
    """Scenario fields overridden, as sorted (name, value) pairs (e.g. max_iterations)."""
    given: tuple[str, ...] = ()
    """Agent fields named explicitly (shown in labels and as table columns)."""

    def __post_init__(self) -> None:
        if not self.scenario_name:
            object.__setattr__(self, "scenario_name", self.scenario.name)
        where = f"run {self.label}: "
        POSITIVE.check("episodes", self.episodes, SweepError, where=where)
        SEED.check("seed", self.seed, SweepError, where=where)

    @classmethod
    def make(
        cls,
        kind: str,
        scenario: str | Scenario = "learnable",
        episodes: int = 1500,
        seed: int = 0,
        overrides: Mapping[str, Any] | None = None,
        **agent: Any,
    ) -> RunSpec:
        """A spec from plain arguments; agent fields by name (``alpha=0.7``).

        Raises:
            SweepError: naming the run and the bad field, before anything runs.
        """
        over = dict(overrides or {})
        name = scenario if isinstance(scenario, str) else scenario.name
        cfg, sc = _resolve(
            kind, agent, scenario, over, _label(kind, agent, name, over, episodes, seed)
        )
        return cls(cfg, sc, episodes, seed, name, _pairs(over), tuple(sorted(agent)))

    # --- derived, computed once per spec ----------------------------------------------------
    @property
    def kind(self) -> str:
        """Agent kind: ``qlearning`` or ``dqn``."""
        return self.agent.kind

    @property
    def agent_fields(self) -> dict[str, Any]:
        """The explicitly named agent fields and their (resolved) values."""
        return {k: getattr(self.agent, k) for k in self.given}

    @property
    def override_fields(self) -> dict[str, Any]:
        """The scenario overrides as a dict."""
        return dict(self.overrides)

    def config_at(self, code_version: str) -> dict:
        """The fully resolved configuration (JSON-safe) with a given code version."""
        sc = self.scenario.to_dict()
        sc.pop("name", None)
        sc.pop("description", None)
        return {
            "format": FORMAT_VERSION,
            "code": code_version,
            "kind": self.kind,
            "agent": _jsonable(self.agent),
            "scenario": _jsonable(sc),
            "episodes": int(self.episodes),
            "seed": int(self.seed),
        }

    def key_at(self, code_version: str) -> str:
        """The key this run has under a given code version (see the module docstring)."""
        text = canonical_json(self.config_at(code_version))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @cached_property
    def config(self) -> dict:
        """The fully resolved configuration the key hashes, at this checkout's code."""
        return self.config_at(CODE_VERSION)

    @cached_property
    def key(self) -> str:
        """12 hex digits of the SHA-256 of :attr:`config`'s canonical JSON."""
        return self.key_at(CODE_VERSION)

    @cached_property
    def label(self) -> str:
        """A short human-readable description."""
        return _label(
            self.kind,
            self.agent_fields,
            self.scenario_name,
            self.override_fields,
            self.episodes,
            self.seed,
        )

    @cached_property
    def columns(self) -> dict[str, Any]:
        """Config columns of this run for the tidy table."""
        cfg, sc = self.agent, self.scenario
        cols: dict[str, Any] = {
            "key": self.key,
            "kind": self.kind,
            "scenario": self.scenario_name,
            "overrides": ",".join(
                f"{k}={_short(v)}" for k, v in self.overrides if k != "max_iterations"
            ),
            "max_iterations": sc.max_iterations,
            "seed": int(self.seed),
            "alpha": float(cfg.alpha),
            "gamma": float(cfg.gamma),
            "hidden": cfg.hidden_label if self.kind == "dqn" else "",
            "update_rule": getattr(cfg, "update_rule", ""),
            "target_rule": getattr(cfg, "target_rule", ""),
        }
        for k, v in self.agent_fields.items():
            if k in EPISODE_COLUMNS:  # e.g. the DQN's ``loss`` field vs the episode's loss
                k = f"agent_{k}"
            if k not in cols:
                scalar = isinstance(v, (int, float, str, bool)) or v is None
                cols[k] = v if scalar else canonical_json(v)
        return cols

    # --- process boundaries ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain data (what workers receive and ``spec.json`` stores): the resolved objects."""
        return {
            "kind": self.kind,
            "agent": _jsonable(self.agent),
            "given": list(self.given),
            "scenario": self.scenario.to_dict(),
            "scenario_name": self.scenario_name,
            "overrides": _jsonable(self.override_fields),
            "episodes": int(self.episodes),
            "seed": int(self.seed),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        """Inverse of :meth:`to_dict` (the objects are rebuilt, and so checked, once)."""
        return cls(
            make_config(d["kind"], **d["agent"]),
            Scenario(**d["scenario"]),
            d["episodes"],
            d["seed"],
            d["scenario_name"],
            _pairs(d.get("overrides") or {}),
            tuple(d.get("given", ())),
        )


def _pairs(mapping: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted((k, _hashable(v)) for k, v in mapping.items()))


def grid(
    kind: str,
    *,
    scenario: str = "learnable",
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    vary: Mapping[str, Sequence[Any]] | None = None,
    **fields: Any,
) -> list[RunSpec]:
    """The runs of a product grid: every combination of ``vary`` values, times every seed.

    Each combination's config and the scenario are resolved once and shared by its seeds.

    Args:
        kind: ``qlearning`` or ``dqn``.
        scenario: a registered scenario name.
        seeds: one run per seed (at least one).
        episodes: training episodes per run.
        iterations: the iteration cap (the scenario override ``max_iterations``); None
            keeps the scenario's own (2000).
        overrides: further scenario fields by name.
        vary: agent fields to sweep, name -> list of values (e.g. ``{"alpha": [0.7, 0.8]}``).
        **fields: fixed agent fields (e.g. ``gamma=0.999, hidden=(20, 20)``).

    Returns:
        The checked specs, seeds innermost.

    Raises:
        SweepError: an empty or repeated seed list, an empty ``vary`` list, or any bad
            field, before anything runs.
    """
    seeds = list(seeds)
    SEEDS.check("seeds", seeds, SweepError, "argument")
    over = dict(overrides or {})
    if iterations is not None:
        POSITIVE.check("iterations", iterations, SweepError, "argument")
        over["max_iterations"] = int(iterations)
    for name, values in (vary or {}).items():
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable) or not values:
            fail(SweepError, name, values, "a non-empty list", "varied field")
    vary = {name: list(values) for name, values in (vary or {}).items()}
    names, pairs = list(vary), _pairs(over)
    specs: list[RunSpec] = []
    sc = None  # resolved with the first combination, then shared
    for combo in itertools.product(*(vary[n] for n in names)):
        agent = {**fields, **dict(zip(names, combo, strict=True))}
        label = _label(kind, agent, scenario, over, episodes, seeds[0])
        cfg, sc = _resolve(kind, agent, sc or scenario, {} if sc else over, label)
        given = tuple(sorted(agent))
        specs += [RunSpec(cfg, sc, episodes, seed, scenario, pairs, given) for seed in seeds]
    return specs


def validate(specs: Sequence[RunSpec]) -> None:
    """Checks that there are runs and that each is a :class:`RunSpec` (specs check their
    own fields when they are made).

    Raises:
        SweepError: no runs, or something else than a spec.
    """
    specs = list(specs)
    if not specs:
        raise SweepError("the sweep has no runs (is a parameter list such as 'seeds' empty?)")
    for s in specs:
        if not isinstance(s, RunSpec):
            raise SweepError(f"not a RunSpec: {s!r}")
