"""The inference's figures, drawn from its tables (never from a simulation).

* :func:`posterior_pairs` -- the ABC-SMC posterior of the world's unknowns as a pair
  plot: each parameter's weighted histogram on the diagonal, the particles (shaded by
  weight) below it, every axis spanning the parameter's prior; the values the registered
  ``gazebo`` uses marked, and the ROS 1 diff-drive's 5 N m default on the torque (a
  check, not a fit);
* :func:`predictive_panels` -- the posterior predictive of each statistic, held-out ones
  first: the simulated draws as a histogram, the authors' value as a line, and their
  percentile among the draws.

Both name their scenario in the title and the data, and return ``(figure, data)`` for
:func:`replication.outputs.figures.show` (PNG, PDF and the
plotted data as CSV beside them).
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

from replication.outputs.figures import style

#: Colours: the posterior, the registered world's value, the check value, the authors'.
POSTERIOR, REGISTERED, CHECK, AUTHORS = "#4c72b0", "#55a868", "#c44e52", "#c44e52"


def _label(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit else name


def posterior_pairs(
    particles: pd.DataFrame,
    priors: Mapping[str, tuple[float, float]],
    units: Mapping[str, str],
    registered: Mapping[str, float],
    checks: Mapping[str, float],
    scenario: str = "gazebo",
) -> tuple[plt.Figure, pd.DataFrame]:
    """The pair plot of a weighted posterior (module docstring).

    Args:
        particles: one row per particle, a column per parameter and ``weight``.
        priors: parameter -> (lo, hi) of its uniform prior (each axis's range).
        units: parameter -> unit ('' for none).
        registered: parameter -> the registered scenario's value (NaN: none).
        checks: parameter -> a value its interval is checked against.
        scenario: the world whose unknowns were inferred (in the title and the data).
    """
    style.setup()
    names = list(priors)
    n = len(names)
    w = particles["weight"].to_numpy(dtype=float)
    shade = 0.15 + 0.85 * w / w.max()
    fig, axes = plt.subplots(n, n, figsize=(1.55 * n + 1.0, 1.55 * n + 1.0), squeeze=False)
    for i, yname in enumerate(names):
        for j, xname in enumerate(names):
            ax = axes[i, j]
            if j > i:
                ax.set_axis_off()
                continue
            if i == j:
                sns.histplot(
                    x=particles[xname], weights=w, bins=20, binrange=priors[xname],
                    stat="density", color=POSTERIOR, ax=ax,
                )  # fmt: skip
                ax.set_ylabel("")
                ax.set_yticks([])
            else:
                colours = np.zeros((len(w), 4))
                colours[:, :3] = mcolors.to_rgb(POSTERIOR)
                colours[:, 3] = shade
                ax.scatter(particles[xname], particles[yname], s=6, c=colours, lw=0)
                ax.set_ylim(priors[yname])
                _mark(ax, registered.get(yname), checks.get(yname), "h")
            ax.set_xlim(priors[xname])
            _mark(ax, registered.get(xname), checks.get(xname), "v")
            ax.set_xlabel(_label(xname, units[xname]) if i == n - 1 else "", fontsize=8)
            if j == 0 and i > 0:
                ax.set_ylabel(_label(yname, units[yname]), fontsize=8)
            elif i != j:
                ax.set_yticklabels([])
            if i != n - 1:
                ax.set_xticklabels([])
            ax.tick_params(labelsize=6)
    handles = [plt.Line2D([], [], color=REGISTERED, ls="--", lw=1, label="registered gazebo")]
    handles += [
        plt.Line2D([], [], color=CHECK, ls=":", lw=1.4, label=f"check: {p} {v:g} {units[p]}")
        for p, v in checks.items()
    ]
    fig.legend(handles=handles, loc="upper right", fontsize=8, frameon=True)
    fig.suptitle(
        style.title("The world's unknowns: ABC-SMC posterior (axes span the priors)", scenario),
        y=0.995,
    )
    fig.tight_layout()
    return fig, particles.assign(scenario=scenario)


def _mark(ax: plt.Axes, registered, check, direction: str) -> None:
    """The registered value (dashed) and the check value (dotted) on one axis."""
    line = ax.axvline if direction == "v" else ax.axhline
    if registered is not None and np.isfinite(registered):
        line(registered, color=REGISTERED, ls="--", lw=1)
    if check is not None and np.isfinite(check):
        line(check, color=CHECK, ls=":", lw=1.4)


def predictive_panels(
    values: pd.DataFrame, table: pd.DataFrame, scenario: str = "gazebo"
) -> tuple[plt.Figure, pd.DataFrame]:
    """The posterior predictive of every statistic of ``table`` (module docstring).

    Args:
        values: one row per posterior draw, a column per statistic.
        table: :func:`replication.paper.posterior.predictive`'s: ``statistic``, ``kind``,
            ``authors``, ``percentile``, one row per statistic.
        scenario: the world simulated (in the title and the data).
    """
    style.setup()
    rows = pd.concat([table[table["kind"] == "held-out"], table[table["kind"] != "held-out"]])
    n = len(rows)
    cols = 4
    fig, axes = plt.subplots(
        -(-n // cols), cols, figsize=(10.0, 2.3 * -(-n // cols)), squeeze=False
    )
    for ax, (_, row) in zip(axes.flat, rows.iterrows(), strict=False):
        x = values[row["statistic"]].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        colour = POSTERIOR if row["kind"] == "held-out" else "0.55"
        lo, hi = np.nanmin([x.min(), row["authors"]]), np.nanmax([x.max(), row["authors"]])
        pad = 0.05 * (hi - lo) if hi > lo else 0.5
        sns.histplot(x=x, bins=20, binrange=(lo - pad, hi + pad), color=colour, ax=ax)
        ax.axvline(row["authors"], color=AUTHORS, lw=1.6)
        ax.set_title(
            f"{row['statistic']} ({row['kind']})\nauthors at percentile {row['percentile']:.0f}",
            fontsize=8,
        )
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.tick_params(labelsize=7)
    for ax in axes.flat[n:]:
        ax.set_axis_off()
    fig.suptitle(
        style.title(
            "Posterior predictive: each statistic over posterior draws (red: the authors')",
            scenario,
        ),
        y=1.0,
    )
    fig.tight_layout()
    return fig, rows.reset_index(drop=True).assign(scenario=scenario)
