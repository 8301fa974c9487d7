"""The command line, ``python -m replication <command>``.

    python -m replication train --config configs/dqn_2x40.yaml   # one agent, its curve
    python -m replication train --config configs/qlearning.yaml --seed 3 --output /tmp/q3
    python -m replication agents                                # the shipped trained agents
    python -m replication rollout dqn-2x40 --seed 0             # a greedy episode of one

``train`` reads a YAML settings file (``yaml.safe_load``; the keys are :data:`KEYS`)::

    kind: dqn                  # qlearning or dqn
    agent: {hidden: [40, 40], gamma: 0.9, alpha: 0.7}   # agent config fields by name
    scenario: gazebo           # a registered scenario
    overrides: {}              # scenario fields by name (e.g. max_iterations: 200)
    episodes: 1500
    seed: 0
    output: build/train/dqn_2x40   # optional (default build/train/<file stem>/seed-<n>)

Every key and value is checked before anything is simulated: an unknown key, a missing
one or a bad value is a :class:`~replication.validation.ReplicationError` naming it. It
trains with :func:`replication.train.run` in this process (a progress bar on stderr),
prints a text learning curve (per tenth of the episodes: mean return, share of
full-length episodes, epsilon, loss) and writes the run with
:meth:`~replication.train.TrainResult.save` into the output directory, atomically.
It does not use the run store: the run is the user's, in the directory the user named,
and a pipeline's cache is left as it was.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml

from replication import env, files, rollout, train
from replication.agents import AGENTS, load_trained, make_config
from replication.analysis import measures
from replication.learners import trained
from replication.runs.spec import RunSpec
from replication.validation import (
    POSITIVE,
    SEED,
    Choice,
    InstanceOf,
    ReplicationError,
    check_names,
    fail,
)
from replication.world.scenarios import get as scenario_get
from replication.world.scenarios import names

#: The keys of a settings file that must be there.
REQUIRED = ("kind", "scenario", "episodes", "seed")
#: Every key a settings file may hold.
KEYS = ("kind", "agent", "scenario", "overrides", "episodes", "seed", "output")
#: The learning curve's rows: this many equal slices of the episodes.
CURVE_ROWS = 10
#: Where ``train`` writes without an ``output`` key, relative to the current directory.
DEFAULT_OUTPUT = Path("build") / "train"
MAPPING = InstanceOf(dict, "a mapping of names to values")


class SettingsError(ReplicationError):
    """A settings file (or a command-line option) the command cannot use."""

    what = "settings key"


@dataclass(frozen=True)
class Settings:
    """A settings file, resolved and checked."""

    spec: RunSpec
    """The run: agent config, scenario, episodes, seed."""
    output: Path
    """The directory the run is written to."""
    text: str
    """The file as read (copied beside the run)."""


def read_settings(
    path: str | Path, seed: int | None = None, output: str | Path | None = None
) -> Settings:
    """Reads and checks a settings file; ``seed`` and ``output`` override its keys.

    Raises:
        SettingsError: an unreadable file, not YAML, not a mapping, an unknown or missing
            key, or a bad value (naming the key and the file), before anything is
            simulated.
    """
    path = Path(path)
    try:
        text = path.read_text()
        data = yaml.safe_load(text)
    except OSError as err:
        fail(SettingsError, "config", str(path), f"a readable YAML file ({err.strerror})", "option")
    except yaml.YAMLError as err:
        raise SettingsError(f"{path} is not YAML: {err}") from None
    try:
        spec = _spec(data, seed)
        out = _output(output if output is not None else data.get("output"), path, spec)
    except ReplicationError as err:
        raise SettingsError(f"{path}: {err}") from None
    return Settings(spec, out, text)


def _spec(data: Any, seed: int | None) -> RunSpec:
    """The run of a settings mapping: every key checked, by the agent config
    (:func:`~replication.agents.make_config`), the scenario registry
    (:func:`~replication.world.scenarios.get`) and :meth:`RunSpec.make`."""
    MAPPING.check("(the file)", data, SettingsError)
    check_names(data, KEYS, SettingsError, "settings key(s)")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise SettingsError(f"missing settings key(s) {', '.join(map(repr, missing))}")
    if seed is not None:
        SEED.check("--seed", seed, SettingsError, "option")
    seed = data["seed"] if seed is None else seed
    agent, overrides = data.get("agent", {}), data.get("overrides", {})
    MAPPING.check("agent", agent, SettingsError)
    MAPPING.check("overrides", overrides, SettingsError)
    Choice(tuple(AGENTS)).check("kind", data["kind"], SettingsError)
    make_config(data["kind"], **dict(agent))
    if not isinstance(data["scenario"], str):
        fail(SettingsError, "scenario", data["scenario"], f"one of {', '.join(names())}")
    scenario_get(data["scenario"], **overrides)
    POSITIVE.check("episodes", data["episodes"], SettingsError)
    SEED.check("seed", seed, SettingsError)
    return RunSpec.make(data["kind"], data["scenario"], data["episodes"], seed, overrides, **agent)


def _output(out: Any, path: Path, spec: RunSpec) -> Path:
    """The output directory: given, else :data:`DEFAULT_OUTPUT` / stem / seed; writable."""
    if out is None:
        out = DEFAULT_OUTPUT / path.stem / f"seed-{spec.seed}"
    if not isinstance(out, (str, Path)) or not str(out):
        fail(SettingsError, "output", out, "a directory path")
    out = Path(out)
    if out.exists() and not out.is_dir():
        fail(SettingsError, "output", str(out), "a directory (this is a file)")
    files.ensure_writable(out.parent, "output")
    return out


def learning_curve(table: pd.DataFrame, rows: int = CURVE_ROWS) -> pd.DataFrame:
    """The per-episode table in ``rows`` equal slices (fewer if there are fewer episodes):
    episodes, mean return, share of full-length episodes, epsilon at the slice's end and
    mean loss (NaN for Q-learning)."""
    full = measures.full_episodes(table)
    out = []
    for idx in np.array_split(np.arange(len(table)), min(rows, len(table))):
        part = table.iloc[idx]
        out.append(
            {
                "episodes": str(idx[0] + 1) + ("" if len(idx) == 1 else f"-{idx[-1] + 1}"),
                "mean return": float(part["return"].mean()),
                "full": float(full[idx].mean()),
                "epsilon": float(part["epsilon"].iloc[-1]),
                "loss": float(part["loss"].mean()) if part["loss"].notna().any() else np.nan,
            }
        )
    return pd.DataFrame(out)


def format_curve(curve: pd.DataFrame) -> str:
    """The curve as fixed-width text (3 significant figures)."""
    width = max(8, *(len(s) for s in curve["episodes"]))
    lines = [f"{'episodes':<{width}}  {'mean return':>11}  {'full':>5}  {'epsilon':>8}  loss"]
    for r in curve.itertuples(index=False):
        loss = "-" if np.isnan(r.loss) else f"{r.loss:.3g}"
        lines.append(
            f"{r.episodes:<{width}}  {r[1]:>11.4g}  {r.full:>5.2f}  {r.epsilon:>8.3g}  {loss}"
        )
    return "\n".join(lines)


def _summary(result: train.TrainResult) -> str:
    first, censored = measures.first_full_episode(result.table)
    last, _ = measures.full_fraction_last(result.table)
    n = len(result.table)
    parts = ["first full-length episode: " + ("none" if censored else str(int(first)))]
    parts.append(f"full in the last {min(100, n)}: {last:.2f}")
    if result.diverged_at is not None:
        parts.append(f"diverged at episode {result.diverged_at + 1} (training stopped)")
    return "; ".join(parts)


def cmd_train(args: argparse.Namespace) -> int:
    """``train``: one agent from a settings file; its curve; where it was written."""
    s = read_settings(args.config, args.seed, args.output)
    spec = s.spec
    print(f"{spec.label} [key {spec.key}]", flush=True)
    result = train.run(spec.agent, spec.scenario, spec.episodes, spec.seed, progress=True)
    print(format_curve(learning_curve(result.table)))
    print(_summary(result))
    with trained.atomic_dir(s.output) as tmp:
        result.save(tmp)
        (tmp / "settings.yaml").write_text(s.text)
    written = ", ".join(sorted(p.name for p in s.output.iterdir()))
    print(f"saved: {s.output} ({written})")
    return 0


def cmd_agents(args: argparse.Namespace) -> int:
    """``agents``: the shipped trained agents, one line per name."""
    root = trained.trained_root(args.root)
    found = trained.names(root)
    if not found:
        print(f"no trained agents in {root}")
        return 0
    for name in found:
        seeds = trained.seeds(name, root)
        c = trained.trained_config(name, seeds[0], root)
        over = ",".join(f"{k}={v}" for k, v in sorted(c.get("overrides", {}).items()))
        print(
            f"{name}: {c['kind']} in {c.get('scenario')}{f'[{over}]' if over else ''}, "
            f"{c.get('episodes')} episodes, seeds {' '.join(map(str, seeds))}"
        )
    return 0


def cmd_rollout(args: argparse.Namespace) -> int:
    """``rollout``: greedy episodes of a shipped agent in the scenario it trained in."""
    POSITIVE.check("--episodes", args.episodes, SettingsError, "option")
    SEED.check("--tilt-seed", args.tilt_seed, SettingsError, "option")
    policy = load_trained(args.name, args.seed, args.root)
    c = trained.trained_config(args.name, args.seed, args.root)
    e = env.load(c["scenario"], seed=0, **c.get("overrides", {}))
    cap = e.scenario.max_iterations
    for k in range(args.episodes):
        table = rollout.rollout(e, policy, seed=args.tilt_seed + k)
        held = int(table["reward"].sum())
        print(
            f"{policy.name} in {c['scenario']}, tilt seed {args.tilt_seed + k}: "
            f"held {held} of {cap} iterations"
        )
    return 0


def parser() -> argparse.ArgumentParser:
    """The command line's parser (one subparser per command)."""
    ap = argparse.ArgumentParser(prog="python -m replication", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="train one agent from a YAML settings file")
    t.add_argument("--config", required=True, type=Path, help="the YAML settings file")
    t.add_argument("--seed", type=int, help="overrides the file's seed")
    t.add_argument("--output", type=Path, help="overrides the file's output directory")
    t.set_defaults(run=cmd_train)
    a = sub.add_parser("agents", help="list the shipped trained agents")
    a.add_argument("--root", type=Path, help="trained agents' directory (default results/trained)")
    a.set_defaults(run=cmd_agents)
    r = sub.add_parser("rollout", help="greedy episodes of a shipped trained agent")
    r.add_argument("name", help="e.g. dqn-2x40 (see the agents command)")
    r.add_argument("--seed", type=int, default=0, help="the training run's seed")
    r.add_argument("--episodes", type=int, default=1, help="greedy episodes")
    r.add_argument("--tilt-seed", type=int, default=0, help="the first episode's tilt seed")
    r.add_argument("--root", type=Path, help="trained agents' directory (default results/trained)")
    r.set_defaults(run=cmd_rollout)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Runs one command; a refused input prints ``error: ...`` and returns 2."""
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except ReplicationError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
