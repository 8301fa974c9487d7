"""The authors' world: their printed output (the pre-fill walk, the DQN episode log)
beside a scenario's simulated one. The authors' rows have the scenario
:data:`~replication.outputs.figures.style.AUTHORS`."""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from replication.outputs.figures import style


def _beside(scenarios: Mapping[str, str]) -> str:
    """``the authors' output beside gazebo, paper`` (the scenarios drawn, in order)."""
    drawn = [s for s in dict.fromkeys(scenarios.values()) if s != style.AUTHORS]
    return f"the {style.AUTHORS}' output" + (f" beside {', '.join(drawn)}" if drawn else "")


def _scenario_of(labels, scenarios: Mapping[str, str] | None) -> dict[str, str]:
    """label -> scenario; a label not in ``scenarios`` is the authors' output."""
    return {label: (scenarios or {}).get(label, style.AUTHORS) for label in labels}


def prefill_traces(
    traces: Mapping[str, np.ndarray],
    quantum: float,
    scenarios: Mapping[str, str] | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """The 1000-iteration random walk without reset: the authors' and each scenario's.

    Top: the true pitch (from quaternion y) against the iteration. Bottom: each
    transition's change of quaternion y in units of ``quantum`` (the authors' per-step
    change): whole-step quanta show as bands at 1, 2, 3; a free robot's changes leave the
    scale (clipped at +-6).

    Args:
        traces: label -> quaternion-y readings (before the first transition, then after
            each), the authors' first.
        quantum: the unit of the bottom panel (:func:`replication.evidence.quantum` of the
            authors' trace).
        scenarios: label -> the scenario simulated; the other labels are the authors'.

    Returns:
        ``(figure, data)``: per trace and iteration (scenario, trace, iteration, qy,
        pitch_deg, steps).
    """
    style.setup()
    labels = list(traces)
    scenario = _scenario_of(labels, scenarios)
    palette = dict(zip(labels, style.palette(len(labels)), strict=True))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.2, 5.6), sharex=True)
    rows = []
    for label in labels:
        qy = np.asarray(traces[label], dtype=float)
        deg = np.degrees(2.0 * np.arcsin(np.clip(qy, -1.0, 1.0)))
        it = np.arange(len(qy))
        top.plot(it, deg, color=palette[label], lw=1.0, label=label)
        steps = np.diff(qy) / quantum
        bottom.plot(it[1:], np.clip(steps, -6, 6), ".", color=palette[label], ms=1.8, alpha=0.7)
        rows.append(
            pd.DataFrame(
                {
                    "scenario": scenario[label],
                    "trace": label,
                    "iteration": it,
                    "qy": qy,
                    "pitch_deg": deg,
                    "steps": np.r_[np.nan, steps],
                }
            )
        )
    for k in range(-3, 4):
        bottom.axhline(k, color="0.85", lw=0.6, zorder=0)
    top.set_ylabel("True pitch (°)")
    top.set_title(
        style.title(
            "A 1000-iteration random walk without reset (the notebook's pre-fill)",
            details=(_beside(scenario),),
        )
    )
    top.legend(fontsize=7, frameon=True)
    bottom.set_ylim(-6.5, 6.5)
    bottom.set_ylabel(f"Change per iteration,\nin steps of {quantum:.3g} (clipped at ±6)")
    bottom.set_xlabel("Iteration")
    fig.tight_layout()
    return fig, pd.concat(rows, ignore_index=True)


def episode_logs(
    logs: Mapping[str, np.ndarray],
    episodes: int = 120,
    cap: int | Mapping[str, int] = 2000,
    scenarios: Mapping[str, str] | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """The first episodes of DQN training logs: the authors' and each seed's of a scenario.

    One row of panels per log: each episode's length as a bar (zero-reward episodes, one
    iteration long, marked below the axis), the cap dashed.

    Args:
        logs: label -> episode lengths in order (a zero-reward episode has length 1).
        episodes: how many first episodes to draw.
        cap: the iteration cap, or label -> each log's cap.
        scenarios: label -> the scenario simulated; the other labels are the authors'.

    Returns:
        ``(figure, data)``: per log and episode (scenario, log, episode, length, zero).
    """
    style.setup()
    labels = list(logs)
    scenario = _scenario_of(labels, scenarios)
    fig, axes = plt.subplots(
        len(labels), 1, figsize=(7.2, 1.15 * len(labels) + 0.8), sharex=True, squeeze=False
    )
    rows = []
    for ax, label in zip(axes[:, 0], labels, strict=True):
        top = cap[label] if isinstance(cap, Mapping) else cap
        n = np.asarray(logs[label], dtype=float)[:episodes]
        ep = np.arange(len(n))
        zero = n <= 1
        ax.bar(ep[~zero], n[~zero], width=0.9, color="#4c72b0")
        ax.plot(ep[zero], np.full(zero.sum(), -0.08 * top), "|", color="#c44e52", ms=5)
        ax.axhline(top, color="0.35", ls="--", lw=0.7)
        ax.set_ylim(-0.15 * top, 1.08 * top)
        ax.set_ylabel(label, fontsize=7, rotation=0, ha="right", va="center")
        ax.set_yticks([0, top])
        rows.append(
            pd.DataFrame(
                {
                    "scenario": scenario[label],
                    "log": label,
                    "episode": ep,
                    "length": n,
                    "zero": zero,
                }
            )
        )
    axes[-1, 0].set_xlabel("Episode (red ticks: zero-reward episodes)")
    fig.suptitle(
        style.title(
            "Episode lengths of the authors' DQN configuration (2×40 ReLU, γ 0.9, α 0.7)",
            details=(_beside(scenario),),
        )
    )
    fig.tight_layout()
    return fig, pd.concat(rows, ignore_index=True)
