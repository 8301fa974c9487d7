"""Fig. 8: pitch against time of every controller and learner, one panel each, in the
scenario rolled out (named in the title and the data)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from replication.outputs.figures import style
from replication.validation import fail


def controllers_title(names: Sequence[str], max_time: float | None = None) -> str:
    """``Pitch against time: PID, fuzzy P and LQR`` -- every controller drawn, by name."""
    names = list(names)
    listed = ", ".join(names[:-1]) + (" and " if len(names) > 1 else "") + names[-1]
    crop = f", the first {max_time:g} s" if max_time is not None else ""
    return f"Pitch against time{crop}: {listed}"


def scenario_of(rollouts: pd.DataFrame, scenario: str | None) -> str:
    """The scenario of stacked rollouts: ``scenario``, else their ``scenario`` column or
    the ``scenario`` of their settings (``attrs``)."""
    if scenario:
        return scenario
    if "scenario" in rollouts and rollouts["scenario"].nunique() == 1:
        return str(rollouts["scenario"].iloc[0])
    if rollouts.attrs.get("scenario"):
        return str(rollouts.attrs["scenario"])
    fail(style.FigureError, "scenario", None, "the scenario rolled out (scenario=<name>)")


def _panel(ax, name: str, sub: pd.DataFrame, colour, held: np.ndarray, limit: float | None) -> None:
    for _, s in sub.groupby("seed"):
        ax.plot(s["time_s"], s["pitch_true_deg"], color=colour, lw=0.8, alpha=0.6)
    if limit is not None:
        for sgn in (-1, 1):
            ax.axhline(sgn * limit, color="0.35", ls="--", lw=0.7)
    ax.axhline(0.0, color="0.6", lw=0.5)
    median = int(np.median(held)) if len(held) else 0
    ax.set_title(f"{name}\n(median {median} iterations held)", fontsize=8)


def pitch_response(
    rollouts: pd.DataFrame,
    limit: float | None = None,
    title: str | None = None,
    max_time: float | None = None,
    paper_caption: str | None = None,
    scenario: str | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 8: true pitch against simulated time, one panel per controller, seeds faint.

    Args:
        rollouts: stacked rollout tables with ``controller`` and ``seed`` columns.
        limit: the pitch limit, drawn dashed (true-pitch degrees).
        title: default: names every controller drawn (:func:`controllers_title`).
        max_time: crop the time axis (s).
        paper_caption: the paper's caption, quoted under the title.
        scenario: the scenario rolled out (default: :func:`scenario_of` the rollouts).

    Returns:
        ``(figure, data)``: the plotted columns (scenario, controller, seed, time_s,
        pitch_true_deg).
    """
    style.setup()
    name = scenario_of(rollouts, scenario)
    names = list(dict.fromkeys(rollouts["controller"]))
    ncol = min(3, len(names))
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(3.4 * ncol, 2.6 * nrow), squeeze=False, sharex=True, sharey=True
    )
    palette = dict(zip(names, style.palette(len(names)), strict=True))
    data = rollouts[["controller", "seed", "time_s", "pitch_true_deg"]]
    # Iterations held inside the limit per seed, from the whole episode (before cropping).
    held_by = rollouts.groupby(["controller", "seed"], sort=False)["reward"].sum()
    if max_time is not None:  # from each rollout's first reading (a reset may wait first)
        start = data.groupby(["controller", "seed"], sort=False)["time_s"].transform("min")
        data = data[data["time_s"] - start <= max_time]
    for k, controller in enumerate(names):
        ax = axes[k // ncol][k % ncol]
        sub = data[data["controller"] == controller]
        _panel(ax, controller, sub, palette[controller], held_by.loc[controller].to_numpy(), limit)
        if k // ncol == nrow - 1:
            ax.set_xlabel("Time (s)")
        if k % ncol == 0:
            ax.set_ylabel("Pitch (°)")
    for k in range(len(names), nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    style.show_tick_labels_of_every_column(axes)
    quoted = f"the paper's Fig. 8: \u201c{paper_caption}\u201d" if paper_caption else None
    text = style.title("Fig. 8", title or controllers_title(names, max_time), name)
    fig.suptitle(text + (f"\n({quoted})" if quoted else ""))
    fig.tight_layout()
    out = data.reset_index(drop=True)
    out.insert(0, "scenario", name)
    return fig, out
