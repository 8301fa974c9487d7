"""The paper's experiments as runs and rollouts, shared by the notebooks and the report.

Each figure's runs are built here from its :mod:`~replication.paper.settings` record, so a
notebook and the report ask for the same runs (the same keys) and the second finds them in
the store. Fig. 8's rollouts (the classical controllers of the authors' earlier paper
beside a model-based LQR and the trained DQN) are written by notebook 04 to
:func:`rollouts_path` for each scenario it is given; the report (notebook 06) reads them
back with :func:`fig8_rollouts` and computes only what is missing.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from replication import controllers, parameters, paths, scenarios
from replication import env as env_mod
from replication.agents import STANDARD_DQN
from replication.paper.settings import CLAIMED, FIG8_DQN, Setting
from replication.rollout import rollout
from replication.runs import store
from replication.runs.spec import RunSpec, grid
from replication.runs.sweep import run_sweep

#: The learners compared across scenarios (notebook 05): the best of each family at the
#: paper's settings, and the DQN again with the standard options.
SCENARIO_LEARNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "Q-learning (alpha 0.8, gamma 0.999)": ("qlearning", {"alpha": 0.8, "gamma": 0.999}),
    "DQN 40x40 (alpha 0.7, gamma 0.9)": ("dqn", {**FIG8_DQN.fields, "alpha": FIG8_DQN.alphas[0]}),
    # Beyond the paper: the same network with the standard DQN options, to show what the
    # authors' recipe (alpha-blended target, L1 loss, no target network) costs.
    "DQN 40x40, standard options": (
        "dqn",
        {**FIG8_DQN.fields, "alpha": FIG8_DQN.alphas[0], **STANDARD_DQN},
    ),
}


# --- training runs ----------------------------------------------------------------------
def specs(
    setting: Setting,
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    **fields: Any,
) -> list[RunSpec]:
    """A figure's runs: its fixed fields, each of its alphas, each seed."""
    return grid(
        setting.kind,
        scenario=scenario,
        seeds=seeds,
        episodes=episodes,
        iterations=iterations,
        vary={"alpha": list(setting.alphas)},
        **setting.fields,
        **fields,
    )


def paper_specs(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> list[RunSpec]:
    """Every training run behind the report's claims (Figs. 4, 6, 7)."""
    return [s for setting in CLAIMED for s in specs(setting, scenario, seeds, episodes, iterations)]


def trained_policies(runs: Sequence[RunSpec]) -> dict[int, Any]:
    """Seed -> greedy policy of each finished run (the runs must be in the store)."""
    return {int(s.seed): store.load_policy(s) for s in runs}


# --- scenarios and the ablation of `learnable` -----------------------------------------------
def ablations(base: str = "learnable", reference: str = "paper") -> dict[str, dict[str, Any]]:
    """``base`` as is, then with each field in which it differs from ``reference`` set back.

    Returns:
        variant label -> scenario overrides of ``base``: ``{"learnable": {}, "learnable,
        command_hold as paper": {"command_hold": 0.1}}`` for the registered scenarios
        (one per field of :data:`replication.scenarios.LEARNABLE_DEVIATIONS`).
    """
    ref, start = scenarios.get(reference), scenarios.get(base)
    out: dict[str, dict[str, Any]] = {base: {}}
    for name in scenarios.deviations(start, ref):
        out[ablation_label(base, name, reference)] = {name: getattr(ref, name)}
    return out


def ablation_label(base: str, field: str, reference: str = "paper") -> str:
    """The variant label of ``base`` with ``field`` set back to ``reference``'s value."""
    return f"{base}, {field} as {reference}"


def scenario_variants(
    names: Sequence[str], with_ablations: bool = True, base: str = "learnable"
) -> dict[str, tuple[str, dict[str, Any]]]:
    """Variant label -> (scenario, overrides): the named scenarios (empty: every registered
    one), then ``base``'s ablations."""
    names = list(names) or list(scenarios.names())
    out: dict[str, tuple[str, dict[str, Any]]] = {n: (n, {}) for n in names}
    if with_ablations:
        for label, over in ablations(base).items():
            out[label] = (base, over)
    return out


def scenario_specs(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    learners: Mapping[str, tuple[str, dict[str, Any]]] | None = None,
    with_ablations: bool = True,
    base: str = "learnable",
) -> list[tuple[RunSpec, str, str]]:
    """Every learner under every scenario variant, as ``(spec, learner, variant)``.

    Two variants can be the same physics (e.g. ``learnable`` with its only deviation set
    back *is* ``paper``): they share a run key and are trained once, but each keeps its
    own rows and label in the table.
    """
    learners = SCENARIO_LEARNERS if learners is None else learners
    out: list[tuple[RunSpec, str, str]] = []
    for variant, (scenario, over) in scenario_variants(names, with_ablations, base).items():
        for learner, (kind, fields) in learners.items():
            runs = grid(
                kind,
                scenario=scenario,
                seeds=seeds,
                episodes=episodes,
                iterations=iterations,
                overrides=over,
                **fields,
            )
            out += [(s, learner, variant) for s in runs]
    return out


def run_scenarios(
    names: Sequence[str],
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    with_ablations: bool = True,
    base: str = "learnable",
    **sweep_kwargs,
) -> pd.DataFrame:
    """Notebook 05's runs: the tidy table with ``learner`` and ``variant`` columns first."""
    triples = scenario_specs(
        names, seeds, episodes, iterations, with_ablations=with_ablations, base=base
    )
    done = run_sweep([s for s, _, _ in triples], **sweep_kwargs)
    frames = []
    for spec, learner, variant in triples:  # one run may serve two variants: copy its rows
        t = done[done["key"] == spec.key].reset_index(drop=True)
        t.insert(0, "variant", variant)
        t.insert(0, "learner", learner)
        frames.append(t)
    table = pd.concat(frames, ignore_index=True)
    table.attrs.update(done.attrs)
    return table


# --- controllers (Fig. 8) ---------------------------------------------------------------------
def controller_policies(e: env_mod.BalanceEnvironment, model_lqr: bool = True) -> list:
    """PID, fuzzy P and LQR with the authors' gains, and the model-based LQR for ``e``."""
    policies = [controllers.PID(), controllers.FuzzyP(), controllers.AuthorsLQR()]
    if model_lqr:
        try:
            policies.append(controllers.ModelLQR(e))
        except (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError) as err:
            warnings.warn(f"model LQR unavailable in {e.scenario.name}: {err}", stacklevel=2)
    return policies


def controller_rollouts(
    scenario: str,
    seeds: Sequence[int],
    iterations: int | None,
    learned: Mapping[int, Any] | None = None,
    recording=None,
    record_seeds: Sequence[int] | None = None,
) -> pd.DataFrame:
    """One episode per controller and seed (the seed draws the initial tilt).

    Args:
        scenario: a registered scenario name.
        seeds: rollout seeds.
        iterations: the iteration cap (scenario override ``max_iterations``).
        learned: seed -> a trained greedy policy to roll out beside the controllers
            (e.g. from :func:`trained_policies`).
        recording: a :class:`replication.recording.Recording` to log the rollouts to.
        record_seeds: the seeds logged to ``recording`` (default: all).

    Returns:
        The rollout tables stacked, with ``controller`` and ``seed`` columns first and the
        ``q_values`` column dropped.
    """
    parameters.check(scenario=scenario, seeds=list(seeds))
    over = {} if iterations is None else {"max_iterations": int(iterations)}
    e = env_mod.load(scenario, seed=0, **over)
    base = controller_policies(e)
    frames = []
    record = set(seeds if record_seeds is None else record_seeds)
    for seed in seeds:
        policies = list(base)
        if learned is not None and seed in learned:
            policies.append(learned[seed])
        for p in policies:
            label = _controller_label(p)
            if recording is not None and seed in record:
                t = recording.rollout(label, e, p, seed=int(seed))
            else:
                t = rollout(e, p, seed=int(seed))
            t = t.drop(columns=["q_values"], errors="ignore")
            t.insert(0, "seed", int(seed))
            t.insert(0, "controller", label)
            frames.append(t)
    out = pd.concat(frames, ignore_index=True)
    out.attrs = {"scenario": scenario}
    return out


def _controller_label(policy) -> str:
    name = policy.name
    return name.rsplit(" seed ", 1)[0] if " seed " in name else name


def rollout_summary(rollouts: pd.DataFrame) -> pd.DataFrame:
    """Per controller and seed: iterations held, whether it held to the cap, RMS pitch."""
    g = rollouts.groupby(["controller", "seed"], sort=False)
    out = g.agg(
        iterations_held=("reward", "sum"),
        iterations=("iteration", "max"),
        truncated=("truncated", "any"),
        rms_pitch_deg=("pitch_true_deg", lambda x: float((x**2).mean() ** 0.5)),
        max_abs_pitch_deg=("pitch_true_deg", lambda x: float(x.abs().max())),
        max_abs_command=("command_m_s", lambda x: float(x.abs().max())),
    ).reset_index()
    out["iterations_held"] = out["iterations_held"].astype(int)
    return out


def rollouts_path(scenario: str) -> Path:
    """Where notebook 04 writes a scenario's Fig. 8 rollouts: ``data/04_rollouts_<scenario>.parquet``."""
    return paths.data() / f"04_rollouts_{scenario}.parquet"


def _settings(scenario, seeds, episodes, iterations, include_dqn) -> dict[str, Any]:
    """What a saved rollout table was made with (its ``attrs``; ``episodes`` None: no DQN)."""
    return {
        "scenario": scenario,
        "seeds": [int(s) for s in seeds],
        "iterations": iterations,
        "episodes": int(episodes) if include_dqn else None,
    }


def run_fig8(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    include_dqn: bool = True,
    recording=None,
    record_seeds: Sequence[int] | None = None,
) -> pd.DataFrame:
    """Fig. 8's rollouts in ``scenario``, written to :func:`rollouts_path`.

    The controllers, and with ``include_dqn`` the greedy policy of Fig. 8's DQN for each
    seed (its runs from the store, trained if missing), one episode per seed.
    """
    learned = None
    if include_dqn:
        runs = specs(FIG8_DQN, scenario, seeds, episodes, iterations)
        run_sweep(runs)
        learned = trained_policies(runs)
    table = controller_rollouts(
        scenario, seeds, iterations, learned=learned, recording=recording, record_seeds=record_seeds
    )
    table.attrs = _settings(scenario, seeds, episodes, iterations, include_dqn)
    table.to_parquet(rollouts_path(scenario), index=False)
    return table


def saved_fig8(
    scenario: str,
    seeds: Sequence[int],
    episodes: int,
    iterations: int | None,
    include_dqn: bool = True,
) -> pd.DataFrame | None:
    """The rollouts :func:`run_fig8` wrote for exactly these settings, else None."""
    path = rollouts_path(scenario)
    if not path.is_file():
        return None
    table = pd.read_parquet(path)
    wanted = _settings(scenario, seeds, episodes, iterations, include_dqn)
    return table if table.attrs == wanted else None


def fig8_rollouts(
    scenario: str, seeds: Sequence[int], episodes: int, iterations: int | None
) -> pd.DataFrame:
    """Fig. 8's rollouts with the DQN: what notebook 04 wrote, or computed (and written)
    now if it wrote none for these settings."""
    saved = saved_fig8(scenario, seeds, episodes, iterations)
    return saved if saved is not None else run_fig8(scenario, seeds, episodes, iterations)
