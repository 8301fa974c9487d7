"""The paper's figures, drawn from tidy tables (never from a simulation).

Every figure is saved as PNG and PDF under ``results/figures/`` with the data drawn in it
beside it (``<name>.csv`` for the plotted summary, ``<name>.seeds.parquet`` for per-seed
curves), so restyling a figure never reruns anything; :func:`show` saves and displays it
in a notebook. Intervals are :func:`replication.analysis.stats.bootstrap`'s. Titles and axes are the paper's
("Rewards vs Episodes", "Episodes", "Rewards").

* Fig. 1 :func:`model_block_diagram`, Fig. 3 :func:`controller_block_diagram` -- drawn
  with matplotlib patches;
* Fig. 2 :func:`robot_render` -- an offscreen MuJoCo render in place of the Gazebo picture;
* Figs. 4, 6, 7 :func:`rewards_vs_episodes` -- as run, small multiples (one panel per
  alpha) of the per-episode median over seeds and each seed's 100-episode moving average;
  with the authors' moving average, the curves overlaid as the mean over seeds with a 95 %
  bootstrap interval, or each seed's line where the seeds split into groups
  (:func:`seeds_split`: some reach the cap and others never do, or their last 100
  episodes lie far apart). Every curve says how many of its seeds reach the cap ("2 of 5 seeds reach 2000"),
  and alphas whose runs are identical are one curve, labelled so;
  :func:`rewards_grid` -- the same per (learner, scenario) panel;
* Fig. 5 :func:`dqn_architecture` -- the layer widths of the DQN configs;
* Fig. 8 :func:`pitch_response` -- pitch against time of every controller and learner.

Degrees carry their sign (:func:`pitch_limit_text`, :func:`display_label`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from IPython.display import Image, display  # noqa: E402
from matplotlib.patches import Ellipse, FancyArrowPatch, FancyBboxPatch  # noqa: E402

from replication import env as env_mod  # noqa: E402
from replication import files, paths  # noqa: E402
from replication.agents import DQNConfig, layer_shapes  # noqa: E402
from replication.analysis import measures  # noqa: E402
from replication.analysis.stats import CI_LEVEL, bootstrap  # noqa: E402
from replication.env import PAPER_ACTIONS  # noqa: E402
from replication.world import (
    model,
    scenarios,  # noqa: E402
)

#: Bootstrap resamples for the figures' intervals (per episode; the claims use more).
N_BOOT = 1000
#: The authors' smoothing window (their notebook plots a 100-episode moving average).
AUTHORS_MOVING_AVERAGE = 100


def setup() -> None:
    """The house style: seaborn whitegrid, paper context, Agg backend."""
    matplotlib.use("Agg")
    sns.set_theme(style="whitegrid", context="paper", font_scale=1.1)


def save(
    fig: plt.Figure,
    name: str,
    data: pd.DataFrame | None = None,
    seeds: pd.DataFrame | None = None,
    directory: str | Path | None = None,
) -> dict[str, Path]:
    """Writes ``name.png``, ``name.pdf`` and the figure's data beside them.

    Args:
        fig: the figure (closed after saving).
        name: file stem, e.g. ``fig4_qlearning``.
        data: the plotted summary, written as ``name.csv``.
        seeds: per-seed data, written as ``name.seeds.parquet``.
        directory: default ``results/figures``.

    Returns:
        kind -> path of every file written (``png``, ``pdf``, ``csv``, ``seeds``).
    """
    d = Path(directory) if directory is not None else paths.figures()
    d.mkdir(parents=True, exist_ok=True)
    out = {"png": d / f"{name}.png", "pdf": d / f"{name}.pdf"}
    try:  # each file under a temporary name, renamed when complete
        with files.atomic_path(out["png"]) as tmp:
            fig.savefig(tmp, format="png", dpi=150, bbox_inches="tight")
        with files.atomic_path(out["pdf"]) as tmp:
            fig.savefig(tmp, format="pdf", bbox_inches="tight")
    finally:
        plt.close(fig)
    if data is not None:
        out["csv"] = files.write_table(data, d / f"{name}.csv")
    if seeds is not None:
        out["seeds"] = files.write_table(seeds, d / f"{name}.seeds.parquet")
    return out


def show(
    fig: plt.Figure,
    name: str,
    data: pd.DataFrame | None = None,
    seeds: pd.DataFrame | None = None,
) -> None:
    """:func:`save`, then display the PNG (in a notebook; a no-op elsewhere)."""
    display(Image(filename=save(fig, name, data, seeds)["png"]))


# ======================================================================================
# Learning curves
# ======================================================================================
def smooth(values: pd.Series, window: int | None) -> pd.Series:
    """The authors' trailing moving average (``window`` episodes; partial at the start)."""
    if not window or window <= 1:
        return values.astype(float)
    return values.astype(float).rolling(window, min_periods=1).mean()


def curve_stats(
    table: pd.DataFrame,
    by: Sequence[str],
    value: str = "return",
    moving_average: int | None = None,
    n_boot: int = N_BOOT,
    level: float = CI_LEVEL,
    seed: int = 0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per curve and episode: the mean over seeds, a percentile-bootstrap interval, the median.

    Each seed's curve is smoothed first (if ``moving_average``); seeds are resampled with
    replacement ``n_boot`` times and the interval is the ``(1 - level)/2`` and
    ``(1 + level)/2`` quantiles of the resampled means. A seed whose run stopped early
    (diverged) is missing from later episodes; means are over the seeds present.

    Returns:
        ``(summary, per_seed)``: summary columns ``*by, episode, mean, ci_lo, ci_hi,
        n_seeds, median``; per_seed columns ``*by, seed, episode, value``.
    """
    by = list(by)
    rows = []
    per_seed = []
    for keys, g in table.groupby(by, sort=False, dropna=False) if by else [((), table)]:
        keys = keys if isinstance(keys, tuple) else (keys,)
        wide = g.pivot_table(
            index="episode", columns="seed", values=value, aggfunc="first"
        ).sort_index()
        index = wide.index
        wide = wide.apply(lambda c, index=index: smooth(c.dropna(), moving_average).reindex(index))
        m = wide.to_numpy(dtype=float)  # (episodes, seeds)
        n_ep = m.shape[0]
        mean, lo, hi = bootstrap(m, n_boot=n_boot, level=level, seed=seed)
        base = dict(zip(by, keys, strict=True))
        rows.append(
            pd.DataFrame(
                {
                    **{k: [v] * n_ep for k, v in base.items()},
                    "episode": wide.index.to_numpy(),
                    "mean": mean,
                    "ci_lo": lo,
                    "ci_hi": hi,
                    "n_seeds": np.sum(~np.isnan(m), axis=1),
                    "median": wide.median(axis=1, skipna=True).to_numpy(),
                }
            )
        )
        long = (
            wide.reset_index().melt(id_vars="episode", var_name="seed", value_name="value").dropna()
        )
        for k, v in reversed(list(base.items())):
            long.insert(0, k, v)
        per_seed.append(long)
    return pd.concat(rows, ignore_index=True), pd.concat(per_seed, ignore_index=True)


def _hue_label(v) -> str:
    return f"{v:g}" if isinstance(v, (float, np.floating)) else str(v)


#: Greek names of the hue columns in legends and panel titles.
HUE_NAMES = {"alpha": "α", "gamma": "γ"}


def display_label(text: str) -> str:
    """A label as a figure prints it: ``5 deg`` as ``5°`` (scenario and ablation names
    spell degrees out; figures print the sign)."""
    return re.sub(r"(\d)\s*deg\b", r"\1°", str(text))


def seeds_reaching_cap(
    table: pd.DataFrame, by: Sequence[str] = (), cap: float | None = None
) -> pd.DataFrame:
    """Per curve and seed: did the seed have a full-length episode, and when first?

    A full-length episode is :func:`replication.analysis.measures.full_episodes`'s (the
    table's ``truncated``); a table without that column counts a return of at least
    ``cap`` (default: its ``max_iterations``).

    Returns:
        Columns ``*by, seed, reached`` (bool) and ``first_full`` (episode, inf if never).
    """
    by = list(by)
    rows = []
    for keys, g in table.groupby([*by, "seed"], sort=False, dropna=False):
        keys = keys if isinstance(keys, tuple) else (keys,)
        run = g.sort_values("episode")
        if "truncated" in run:
            first = measures.first_full_episode(run)[0]
        else:
            top = cap if cap is not None else float(run["max_iterations"].iloc[0])
            hit = np.flatnonzero(run["return"].to_numpy(dtype=float) >= top)
            first = float(hit[0] + 1) if len(hit) else math.inf
        rows.append({**dict(zip([*by, "seed"], keys, strict=True)), "first_full": first})
    out = pd.DataFrame(rows, columns=[*by, "seed", "first_full"])
    out.insert(len(by) + 1, "reached", np.isfinite(out["first_full"].to_numpy(dtype=float)))
    return out


def reach_count(table: pd.DataFrame, cap: float | None = None) -> tuple[int, int]:
    """``(k, n)``: ``k`` of the ``n`` seeds of one curve have a full-length episode."""
    r = seeds_reaching_cap(table, cap=cap)
    return int(r["reached"].sum()), len(r)


#: Seeds whose last-100-episode means are further apart than this share of the cap are
#: drawn one by one (a mean between two groups would match no seed).
SPLIT_GAP = 0.25


def seeds_split(
    table: pd.DataFrame, cap: float | None = None, window: int = AUTHORS_MOVING_AVERAGE
) -> bool:
    """Do one curve's seeds fall into groups a mean would misrepresent?

    True if some seeds reach the cap and others never do (:func:`reach_count`), or if the
    seeds' mean rewards over their last ``window`` episodes
    (:func:`~replication.analysis.measures.mean_return_last`), sorted, have a gap wider
    than :data:`SPLIT_GAP` of the cap (of the largest reward if the cap is unknown).
    """
    k, n = reach_count(table, cap)
    if 0 < k < n:
        return True
    last = np.sort([measures.mean_return_last(run, window)[0] for _, run in table.groupby("seed")])
    top = _cap_of(table, cap) or float(table["return"].max())
    return len(last) > 1 and bool(np.diff(last).max() > SPLIT_GAP * top)


def reach_text(k: int, n: int, cap: float | None) -> str:
    """``k of n seeds reach <cap>`` (``reach the cap`` if the cap is unknown)."""
    top = f"{cap:g}" if cap is not None else "the cap"
    return f"{k} of {n} seed{'s' if n != 1 else ''} reach{'es' if n == 1 else ''} {top}"


def identical_levels(table: pd.DataFrame, hue: str) -> list[list]:
    """The ``hue`` levels in the table's order, those whose runs are identical episode for
    episode for every seed (:func:`replication.analysis.measures.identical_across`) in one
    group; every other level alone."""
    levels = list(dict.fromkeys(table[hue].tolist()))
    if all(isinstance(v, (int, float, np.number)) for v in levels):
        levels = sorted(levels)
    needed = {"length", "seed", "episode"}
    if hue not in measures.CONFIG_COLUMNS or not needed <= set(table.columns) or len(levels) < 2:
        return [[v] for v in levels]
    same = measures.identical_across(table, hue)
    groups: list[list] = []
    seen: set = set()
    merged = [set(vs) for vs in same[hue]] if len(same) else []
    for v in levels:
        if v in seen:
            continue
        group = next((m for m in merged if v in m), {v})
        ordered = [u for u in levels if u in group]
        groups.append(ordered)
        seen.update(ordered)
    return groups


def curve_label(levels: Sequence, hue: str, name: str | None = None) -> str:
    """``α 0.7``, or for identical runs ``α 0.65 = 0.7 = 0.8, identical runs``."""
    name = name or HUE_NAMES.get(hue, hue)
    values = " = ".join(_hue_label(v) for v in sorted(levels))
    return f"{name} {values}" + (", identical runs" if len(levels) > 1 else "")


def _cap_of(table: pd.DataFrame, cap: float | None) -> float | None:
    if cap is not None:
        return cap
    if "max_iterations" in table and table["max_iterations"].nunique() == 1:
        return float(table["max_iterations"].iloc[0])
    return None


def _raw_panel(
    ax: plt.Axes, sub: pd.DataFrame, colour, window: int, cap: float | None
) -> tuple[int, int]:
    """One curve's raw rewards: the per-episode median over seeds in a light line, each
    seed's ``window``-episode moving average on top, and ``k of n seeds reach <cap>``."""
    wide = sub.pivot_table(index="episode", columns="seed", values="return", aggfunc="first")
    wide = wide.sort_index()
    ax.plot(wide.index, wide.median(axis=1), color=colour, alpha=0.3, lw=0.5, zorder=1)
    for s in wide.columns:
        ma = smooth(wide[s].dropna(), window)
        ax.plot(ma.index, ma.to_numpy(), color=colour, lw=1.1, alpha=0.95, zorder=3)
    return reach_count(sub, cap)


def _summary_curve(
    ax: plt.Axes, sub: pd.DataFrame, colour, label: str, window: int | None, cap: float | None
) -> None:
    """One curve, smoothed: each seed's own line if the seeds split (:func:`seeds_split`),
    else the mean over seeds with its 95 % interval and the seeds faint."""
    summary, per_seed = curve_stats(sub, [], moving_average=window)
    k, n = reach_count(sub, cap)
    split = seeds_split(sub, cap)
    text = reach_text(k, n, cap)
    if split:
        first = True
        for _, s in per_seed.groupby("seed"):
            ax.plot(
                s["episode"],
                s["value"],
                color=colour,
                lw=1.1,
                label=f"{label}: {text}, each seed" if first else None,
            )
            first = False
        return
    for _, s in per_seed.groupby("seed"):
        ax.plot(s["episode"], s["value"], color=colour, alpha=0.18, lw=0.6)
    ax.fill_between(
        summary["episode"], summary["ci_lo"], summary["ci_hi"], color=colour, alpha=0.25, lw=0
    )
    ax.plot(
        summary["episode"],
        summary["mean"],
        color=colour,
        lw=1.6,
        label=f"{label}: {text}, mean and 95 % CI",
    )


def _finish(ax: plt.Axes, cap: float | None) -> None:
    if cap is not None:
        ax.axhline(cap, color="0.3", ls="--", lw=0.8, zorder=2)
        ax.set_ylim(-0.04 * cap, 1.1 * cap)
    ax.set_xlim(left=0)


def _raw_legend(fig: plt.Figure, colour, window: int) -> None:
    handles = [
        plt.Line2D([], [], color=colour, alpha=0.35, lw=0.8),
        plt.Line2D([], [], color=colour, lw=1.2),
    ]
    fig.legend(
        handles,
        ["median over seeds, per episode", f"each seed, {window}-episode moving average"],
        loc="lower center",
        ncol=2,
        frameon=False,
        fontsize=8,
    )


def rewards_vs_episodes(
    table: pd.DataFrame,
    hue: str = "alpha",
    title: str = "Rewards vs Episodes",
    moving_average: int | None = None,
    hue_name: str | None = None,
    cap: int | None = None,
    window: int = AUTHORS_MOVING_AVERAGE,
) -> tuple[plt.Figure, pd.DataFrame, pd.DataFrame]:
    """Rewards vs episodes, one colour per ``hue`` value; identical runs drawn once.

    Levels of ``hue`` whose runs are identical (:func:`identical_levels`) are one curve,
    labelled so (``α 0.65 = 0.7 = 0.8, identical runs``). Every curve states how many of
    its seeds reach the cap.

    * As run (``moving_average`` None): small multiples, one panel per curve, each with
      the per-episode median over seeds in a light line and each seed's ``window``-episode
      moving average on top.
    * Smoothed (``moving_average``, the authors' figure): the curves overlaid, each as the
      mean over seeds with a 95 % bootstrap interval -- or, where the seeds split into
      groups (:func:`seeds_split`), as each seed's line (a mean would match no seed).

    Args:
        table: a tidy sweep table (``episode``, ``seed``, ``return`` and ``hue``).
        hue: the config column that tells the curves apart (``alpha`` in the paper).
        title: the paper's caption.
        moving_average: smooth each seed with the authors' trailing window first.
        hue_name: name of ``hue`` in labels (default: Greek for alpha/gamma).
        cap: the episode cap (the maximum reward), drawn dashed (default: the table's
            ``max_iterations``).
        window: the as-run panels' moving average.

    Returns:
        ``(figure, summary, per_seed)`` -- the summary (every level, identical or not) and
        per-seed data drawn.
    """
    setup()
    summary, per_seed = curve_stats(table, [hue], moving_average=moving_average)
    cap = _cap_of(table, cap)
    groups = identical_levels(table, hue)
    palette = sns.color_palette("deep", len(groups))
    labels = [curve_label(g, hue, hue_name) for g in groups]
    if moving_average is None:
        fig, axes = plt.subplots(
            1,
            len(groups),
            figsize=(max(5.6, 3.6 * len(groups) + 0.6), 3.4),
            squeeze=False,
            sharey=True,
        )
        for ax, group, colour, label in zip(axes[0], groups, palette, labels, strict=True):
            k, n = _raw_panel(ax, table[table[hue] == group[0]], colour, window, cap)
            _finish(ax, cap)
            ax.set_title(f"{label}\n{reach_text(k, n, cap)}", fontsize=9)
            ax.set_xlabel("Episodes")
        axes[0][0].set_ylabel("Rewards")
        fig.suptitle(title)
        _raw_legend(fig, "0.3", window)
        fig.tight_layout(rect=(0, 0.07, 1, 1))
        return fig, summary, per_seed
    fig, ax = plt.subplots(figsize=(6.8, 4.4))
    for group, colour, label in zip(groups, palette, labels, strict=True):
        _summary_curve(ax, table[table[hue] == group[0]], colour, label, moving_average, cap)
    _finish(ax, cap)
    ax.legend(frameon=True, fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1)
    ax.set_title(title)
    ax.set_xlabel("Episodes")
    ax.set_ylabel(f"Rewards ({moving_average}-episode moving average)")
    fig.tight_layout()
    return fig, summary, per_seed


def show_tick_labels_of_every_column(axes: np.ndarray) -> None:
    """With a shared x axis, each column's lowest visible panel gets the tick labels and
    the label (matplotlib draws them only on the bottom row, which may be hidden)."""
    nrow, ncol = axes.shape
    for j in range(ncol):
        visible = [i for i in range(nrow) if axes[i][j].get_visible()]
        if not visible:
            continue
        lowest = axes[visible[-1]][j]
        lowest.xaxis.set_tick_params(labelbottom=True)
        if not lowest.get_xlabel():
            lowest.set_xlabel(axes[nrow - 1][0].get_xlabel() or axes[visible[-1]][0].get_xlabel())


def rewards_grid(
    table: pd.DataFrame,
    row: str,
    col: str,
    title: str = "Rewards vs Episodes",
    moving_average: int | None = None,
    cap: int | None = None,
    window: int = AUTHORS_MOVING_AVERAGE,
    max_columns: int = 6,
) -> tuple[plt.Figure, pd.DataFrame, pd.DataFrame]:
    """Small multiples, one panel per (row, col) value, each panel one curve drawn as
    :func:`rewards_vs_episodes` draws it (as run: per-episode median and each seed's
    moving average; smoothed: mean and interval, or each seed where seeds split), with
    ``k of n seeds reach <cap>`` in every panel. More than ``max_columns`` values of
    ``col`` and fewer of ``row``: the two are swapped, so the grid grows down, not wide."""
    setup()
    if table[col].nunique() > max_columns and table[row].nunique() < table[col].nunique():
        row, col = col, row
    rows = list(dict.fromkeys(table[row]))
    cols = list(dict.fromkeys(table[col]))
    fig, axes = plt.subplots(
        len(rows),
        len(cols),
        figsize=(3.2 * len(cols), 2.6 * len(rows) + 0.5),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    palette = sns.color_palette("deep", len(rows))
    summaries, seeds = [], []
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            ax = axes[i][j]
            sub = table[(table[row] == r) & (table[col] == c)]
            if sub.empty:
                ax.set_visible(False)
                continue
            top = _cap_of(sub, cap)
            if moving_average is None:
                k, n = _raw_panel(ax, sub, palette[i], window, top)
            else:
                _summary_curve(ax, sub, palette[i], "", moving_average, top)
                k, n = reach_count(sub, top)
                split = seeds_split(sub, top)
            _finish(ax, top)
            s, p = curve_stats(sub, [], moving_average=moving_average)
            for frame in (s, p):
                frame.insert(0, col, c)
                frame.insert(0, row, r)
            summaries.append(s)
            seeds.append(p)
            drawn = ""
            if moving_average is not None:
                drawn = "; each seed" if split else "; mean, 95 % CI"
            ax.set_title(f"{display_label(c)}\n{reach_text(k, n, top)}{drawn}", fontsize=8)
            ax.set_xlabel("Episodes" if i == len(rows) - 1 else "")
            ax.set_ylabel(f"{r}\nRewards" if j == 0 else "", fontsize=8)
    show_tick_labels_of_every_column(axes)
    fig.suptitle(title + (f" ({moving_average}-episode moving average)" if moving_average else ""))
    height = fig.get_figheight()  # the title's and the legend's room in inches, however tall
    top = 1 - 0.45 / height
    if moving_average is None:
        _raw_legend(fig, "0.3", window)
        fig.tight_layout(rect=(0, 0.35 / height, 1, top))
    else:
        fig.tight_layout(rect=(0, 0, 1, top))
    return fig, pd.concat(summaries, ignore_index=True), pd.concat(seeds, ignore_index=True)


# ======================================================================================
# Block diagrams (Figs. 1 and 3)
# ======================================================================================
def _box(ax, xy, text, w=0.22, h=0.12, colour="#dbe8f6", fontsize=8.0):
    x, y = xy
    patch = FancyBboxPatch(
        (x - w / 2, y - h / 2),
        w,
        h,
        boxstyle="round,pad=0.005,rounding_size=0.015",
        fc=colour,
        ec="0.2",
        lw=1.0,
    )
    ax.add_patch(patch)
    ax.text(x, y, text, ha="center", va="center", fontsize=fontsize, linespacing=1.3)
    return (x, y, w, h)


def _arrow(ax, a, b, text="", at=None, connection="arc3", fontsize=7.5, ha="center"):
    """An arrow from ``a`` to ``b``; its label at ``at`` (default: just above the middle)."""
    arrow = FancyArrowPatch(
        a, b, arrowstyle="-|>", mutation_scale=11, lw=1.0, color="0.15", connectionstyle=connection
    )
    ax.add_patch(arrow)
    if text:
        x, y = at if at is not None else ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2 + 0.03)
        ax.text(x, y, text, ha=ha, va="bottom" if at is None else "center", fontsize=fontsize)


def _edge(box, side):
    x, y, w, h = box
    sides = {"l": (x - w / 2, y), "r": (x + w / 2, y), "t": (x, y + h / 2), "b": (x, y - h / 2)}
    return sides[side]


def _canvas(width: float, height: float):
    fig, ax = plt.subplots(figsize=(width, height))
    ax.set_position([0, 0, 1, 0.9])
    ax.set_axis_off()
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    return fig, ax


def pitch_limit_text(sc: scenarios.Scenario, sign: bool = True) -> str:
    """The pitch limit with its degree sign: ``±5°``; with the authors' quaternion-y
    reading, its "degrees" and the true pitch they stand for (``±4.87° quat-y (9.75° true)``)."""
    pm = "±" if sign else ""
    if sc.pitch_reading == "true":
        return f"{pm}{sc.pitch_limit:.3g}°" + ("" if sign else " (true pitch)")
    true = env_mod.true_pitch_limit(sc)
    return f"{pm}{sc.pitch_limit:.3g}° quat-y ({true:.3g}° true)"


def model_block_diagram(scenario=None) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 1, "Simple Block Diagram of the Model": chassis, wheels, drive, IMU, controller.

    Numbers (masses, sizes, limits) are read from :mod:`replication.world.model` and the
    scenario, so the diagram shows the model that is simulated.

    Returns:
        ``(figure, blocks)``: the blocks and their labels as a table.
    """
    sc = scenarios.get(scenario or "paper")
    setup()
    fig, ax = _canvas(7.6, 3.6)
    hx, hy, hz = model.CHASSIS_HALF_SIZE
    hold = f"new command every {sc.command_hold:g} s" if sc.command_hold else "command at once"
    limit = pitch_limit_text(sc).replace(" (", "\n(")  # the true-pitch equivalent below
    labels = {
        "controller": "Controller\nQ-learning, DQN,\nPID, fuzzy, LQR",
        "drive": f"Differential drive\nvelocity servos\n|τ| ≤ {sc.torque_limit:g} N·m, {hold}",
        "wheels": f"Two wheels\nr {model.WHEEL_RADIUS * 1000:.1f} mm\n{model.WHEEL_MASS * 1000:.1f} g each",
        "chassis": f"Chassis (box)\n{2 * hx * 1000:.0f} × {2 * hy * 1000:.0f} × {2 * hz * 1000:.0f} mm\n"
        f"{model.CHASSIS_MASS * 1000:.0f} g, CoM x {sc.com_x * 1000:+.1f} mm",
        "imu": f"IMU on the chassis\nreading: {sc.pitch_reading}\nlimit {limit}",
    }
    pos = {
        "controller": (0.12, 0.5),
        "drive": (0.47, 0.8),
        "wheels": (0.85, 0.8),
        "chassis": (0.85, 0.2),
        "imu": (0.47, 0.2),
    }
    widths = {"drive": 0.3, "chassis": 0.27}
    colours = {"controller": "#f6e3c7", "imu": "#e0f0d8"}
    boxes = {
        k: _box(
            ax, pos[k], labels[k], w=widths.get(k, 0.22), h=0.27, colour=colours.get(k, "#dbe8f6")
        )
        for k in pos
    }
    _arrow(
        ax,
        _edge(boxes["controller"], "t"),
        _edge(boxes["drive"], "l"),
        "wheel command\nv (m/s)",
        at=(0.13, 0.84),
        connection="angle,angleA=90,angleB=180,rad=0",
    )
    _arrow(ax, _edge(boxes["drive"], "r"), _edge(boxes["wheels"], "l"), "torque")
    _arrow(
        ax,
        _edge(boxes["wheels"], "b"),
        _edge(boxes["chassis"], "t"),
        "hinge joints\n(axle)",
        at=(0.87, 0.5),
        ha="left",
    )
    _arrow(ax, _edge(boxes["chassis"], "l"), _edge(boxes["imu"], "r"), "orientation")
    _arrow(
        ax,
        _edge(boxes["imu"], "l"),
        _edge(boxes["controller"], "b"),
        "pitch",
        at=(0.2, 0.17),
        connection="angle,angleA=180,angleB=-90,rad=0",
    )
    fig.suptitle("Simple Block Diagram of the Model", y=0.98)
    blocks = pd.DataFrame(
        {"block": list(labels), "label": [labels[k].replace("\n", " ") for k in labels]}
    )
    return fig, blocks


def controller_block_diagram(scenario=None) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 3, "Controller Block Diagram": the feedback loop the controllers close.

    Returns:
        ``(figure, blocks)``.
    """
    sc = scenarios.get(scenario or "paper")
    setup()
    width, height = 7.6, 2.8
    fig, ax = _canvas(width, height)
    r = 0.17  # inches: a circle in a non-square data frame
    sx, sy = 0.17, 0.62
    ax.add_patch(
        Ellipse((sx, sy), 2 * r / width, 2 * r / (0.9 * height), fc="white", ec="0.2", lw=1.0)
    )
    ax.text(sx, sy, "Σ", ha="center", va="center", fontsize=10)
    ax.text(sx - 0.035, sy - 0.14, "−", fontsize=11)
    dx = r / width
    labels = {
        "controller": "Controller\n(policy or control law)",
        "plant": f"Robot (MuJoCo)\n{sc.iteration_seconds * 1000:g} ms per iteration",
        "sensor": f"IMU\npitch reading: {sc.pitch_reading}",
    }
    boxes = {
        "controller": _box(ax, (0.42, sy), labels["controller"], w=0.22, h=0.26, colour="#f6e3c7"),
        "plant": _box(ax, (0.74, sy), labels["plant"], w=0.22, h=0.26),
        "sensor": _box(ax, (0.58, 0.16), labels["sensor"], w=0.22, h=0.24, colour="#e0f0d8"),
    }
    _arrow(ax, (0.0, sy), (sx - dx, sy), "set point 0°", at=(0.06, sy + 0.1))
    _arrow(ax, (sx + dx, sy), _edge(boxes["controller"], "l"), "error")
    _arrow(ax, _edge(boxes["controller"], "r"), _edge(boxes["plant"], "l"), "v (m/s)")
    _arrow(ax, _edge(boxes["plant"], "r"), (1.0, sy), "pitch θ")
    _arrow(
        ax, (0.93, sy), _edge(boxes["sensor"], "r"), connection="angle,angleA=-90,angleB=0,rad=0"
    )
    _arrow(
        ax,
        _edge(boxes["sensor"], "l"),
        (sx, sy - r / (0.9 * height)),
        connection="angle,angleA=180,angleB=-90,rad=0",
    )
    ax.text(
        0.5,
        0.97,
        f"the episode ends when |reading| ≥ {pitch_limit_text(sc, sign=False)}",
        ha="center",
        va="top",
        fontsize=8,
        color="0.3",
    )
    fig.suptitle("Controller Block Diagram", y=0.99)
    blocks = pd.DataFrame(
        {"block": list(labels), "label": [v.replace("\n", " ") for v in labels.values()]}
    )
    return fig, blocks


# ======================================================================================
# Fig. 2: the robot
# ======================================================================================
def render_free_camera(
    physics,
    height: int = 480,
    width: int = 640,
    azimuth: float = 135.0,
    elevation: float = -15.0,
    distance: float = 0.55,
) -> np.ndarray:
    """An RGB image from a free camera looking at the chassis (``mujoco.Renderer``, EGL)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = physics.named.data.xpos["chassis"]
    cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
    with mujoco.Renderer(physics.model.ptr, height, width) as renderer:
        renderer.update_scene(physics.data.ptr, camera=cam)
        return renderer.render().copy()


def robot_render(
    scenario: str = "learnable",
    seed: int = 0,
    height: int = 480,
    width: int = 640,
    cameras: Sequence[str] = ("free", "side"),
) -> tuple[plt.Figure, pd.DataFrame, list[np.ndarray]]:
    """Fig. 2: offscreen MuJoCo renders of the robot at its initial pose (EGL).

    Args:
        scenario: the scenario whose model is rendered.
        seed: draws the initial tilt.
        height, width: image size (at most the MJCF's offscreen buffer, 480 x 640).
        cameras: ``free`` (an oblique view of the chassis) and/or MJCF cameras
            (``side``, ``tracking``).

    Returns:
        ``(figure, geoms, images)``: the geoms drawn (name, type, size) and the raw images.
    """
    e = env_mod.load(scenario, seed=seed)
    e.reset_reading()
    mujoco.mj_forward(e.physics.model.ptr, e.physics.data.ptr)
    images = [
        render_free_camera(e.physics, height, width)
        if c == "free"
        else e.physics.render(height, width, camera_id=c)
        for c in cameras
    ]
    setup()
    fig, axes = plt.subplots(1, len(images), figsize=(4.8 * len(images), 3.8), squeeze=False)
    for ax, img, cam in zip(axes[0], images, cameras, strict=True):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"camera '{cam}'", fontsize=8)
    fig.suptitle(f"MuJoCo model ({e.scenario.name}, initial pitch {e.physics.pitch():.2f}°)")
    m = e.physics.named.model
    geoms = pd.DataFrame(
        [
            {
                "geom": g,
                "type": int(m.geom_type[g]),
                "size_0": float(m.geom_size[g][0]),
                "size_1": float(m.geom_size[g][1]),
                "size_2": float(m.geom_size[g][2]),
            }
            for g in ("chassis", "left_wheel", "right_wheel")
        ]
    )
    return fig, geoms, images


# ======================================================================================
# Fig. 5: the DQN
# ======================================================================================
def network_layers(config: DQNConfig) -> pd.DataFrame:
    """Layer widths of a DQN config's Q network (:func:`replication.agents.layer_shapes`).

    Returns:
        One row per layer: ``layer``, ``width``, ``activation``, ``parameters``.
    """
    shapes = layer_shapes(config.hidden, len(config.actions))
    rows = [{"layer": "input (pitch)", "width": shapes[0][1], "activation": "", "parameters": 0}]
    for i, (out, fan_in) in enumerate(shapes):
        last = i == len(shapes) - 1
        rows.append(
            {
                "layer": "output Q(s, a)" if last else f"hidden {i + 1}",
                "width": out,
                "activation": "linear" if last else "ReLU",
                "parameters": fan_in * out + out,
            }
        )
    return pd.DataFrame(rows)


#: Where Fig. 5 draws its neurons (axes fraction): the captions sit below, clear of them.
NODES_CENTRE, NODES_HALF_HEIGHT = 0.57, 0.37
#: The least distance between neurons of a narrow layer (axes fraction).
NODES_MIN_STEP = 0.06


def dqn_architecture(
    configs: Mapping[str, object], actions: Sequence[float] | None = None
) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 5: each network drawn neuron by neuron from its actual layer widths.

    Args:
        configs: panel title -> a ``DQNConfig``.
        actions: output labels (default: the paper's 10 velocities).

    Returns:
        ``(figure, layers)`` with a ``network`` column.
    """
    actions = PAPER_ACTIONS if actions is None else actions
    setup()
    fig, axes = plt.subplots(1, len(configs), figsize=(4.6 * len(configs), 4.4), squeeze=False)
    tables = []
    for ax, (title, cfg) in zip(axes[0], configs.items(), strict=True):
        layers = network_layers(cfg)
        layers.insert(0, "network", title)
        tables.append(layers)
        widths = layers["width"].tolist()
        xs = np.linspace(0.08, 0.92, len(widths))
        biggest = max(widths)
        coords = []
        for x, n in zip(xs, widths, strict=True):
            # The widest layer fills the height; a narrow one (the 10 outputs, each
            # labelled) is spread to at least NODES_MIN_STEP between neurons.
            step = max(2 * NODES_HALF_HEIGHT / max(biggest - 1, 1), NODES_MIN_STEP)
            half = min(NODES_HALF_HEIGHT, step * (n - 1) / 2)
            ys = np.linspace(NODES_CENTRE - half, NODES_CENTRE + half, n)
            coords.append((x, ys))
        for (x0, y0), (x1, y1) in zip(coords[:-1], coords[1:], strict=True):
            for a in y0:
                ax.plot([x0, x1], np.c_[np.full_like(y1, a), y1].T, color="0.6", lw=0.25, alpha=0.5)
        radius = min(0.012, 0.35 / biggest)
        for k, ((x, ys), row) in enumerate(zip(coords, layers.itertuples(), strict=True)):
            colour = "#f6e3c7" if k == 0 else ("#e0f0d8" if k == len(coords) - 1 else "#dbe8f6")
            for y in ys:
                ax.add_patch(plt.Circle((x, y), radius, fc=colour, ec="0.25", lw=0.5, zorder=3))
            caption = f"{row.layer}\n{row.width}" + (f" {row.activation}" if row.activation else "")
            ax.text(x, 0.02, caption, ha="center", va="bottom", fontsize=7)
        x_out, y_out = coords[-1]
        if len(y_out) == len(actions):
            for y, a in zip(y_out[::-1], actions, strict=True):
                ax.text(x_out + 0.03, y, f"{a:g}", va="center", fontsize=6)
        ax.set_xlim(0, 1.02)
        ax.set_ylim(0, 1)
        ax.set_aspect("auto")
        ax.set_axis_off()
        n_params = int(layers["parameters"].sum())
        ax.set_title(f"{title}\n{n_params} parameters", fontsize=9)
    fig.suptitle("Sample Deep Q Network Architecture")
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig, pd.concat(tables, ignore_index=True)


# ======================================================================================
# Fig. 8: pitch responses
# ======================================================================================
def controllers_title(names: Sequence[str], max_time: float | None = None) -> str:
    """``Pitch against time: PID, fuzzy P and LQR`` -- every controller drawn, by name."""
    names = list(names)
    listed = ", ".join(names[:-1]) + (" and " if len(names) > 1 else "") + names[-1]
    crop = f", the first {max_time:g} s" if max_time is not None else ""
    return f"Pitch against time{crop}: {listed}"


def pitch_response(
    rollouts: pd.DataFrame,
    limit: float | None = None,
    title: str | None = None,
    max_time: float | None = None,
    paper_caption: str | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 8: true pitch against simulated time, one panel per controller, seeds faint.

    Args:
        rollouts: stacked rollout tables with ``controller`` and ``seed`` columns.
        limit: the pitch limit, drawn dashed (true-pitch degrees).
        title: default: names every controller drawn (:func:`controllers_title`).
        max_time: crop the time axis (s).
        paper_caption: the paper's caption, quoted under the title.

    Returns:
        ``(figure, data)``: the plotted columns (controller, seed, time_s, pitch_true_deg).
    """
    setup()
    names = list(dict.fromkeys(rollouts["controller"]))
    ncol = min(3, len(names))
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(3.4 * ncol, 2.6 * nrow), squeeze=False, sharex=True, sharey=True
    )
    palette = dict(zip(names, sns.color_palette("deep", len(names)), strict=True))
    data = rollouts[["controller", "seed", "time_s", "pitch_true_deg"]]
    # Iterations held inside the limit per seed, from the whole episode (before cropping).
    held_by = rollouts.groupby(["controller", "seed"], sort=False)["reward"].sum()
    if max_time is not None:
        data = data[data["time_s"] <= max_time]
    for k, name in enumerate(names):
        ax = axes[k // ncol][k % ncol]
        sub = data[data["controller"] == name]
        for _, s in sub.groupby("seed"):
            ax.plot(s["time_s"], s["pitch_true_deg"], color=palette[name], lw=0.8, alpha=0.6)
        held = held_by.loc[name].to_numpy()
        if limit is not None:
            for sgn in (-1, 1):
                ax.axhline(sgn * limit, color="0.35", ls="--", lw=0.7)
        ax.axhline(0.0, color="0.6", lw=0.5)
        ax.set_title(
            f"{name}\n(median {int(np.median(held)) if len(held) else 0} iterations held)",
            fontsize=8,
        )
        if k // ncol == nrow - 1:
            ax.set_xlabel("Time (s)")
        if k % ncol == 0:
            ax.set_ylabel("Pitch (°)")
    for k in range(len(names), nrow * ncol):
        axes[k // ncol][k % ncol].set_visible(False)
    show_tick_labels_of_every_column(axes)
    title = title or controllers_title(names, max_time)
    if paper_caption:
        title += f"\n(the paper's Fig. 8: \u201c{paper_caption}\u201d)"
    fig.suptitle(title)
    fig.tight_layout()
    return fig, data.reset_index(drop=True)


# ======================================================================================
# The authors' world: their printed output beside a scenario's
# ======================================================================================
def prefill_traces(
    traces: Mapping[str, np.ndarray], quantum: float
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
    """
    setup()
    labels = list(traces)
    palette = dict(zip(labels, sns.color_palette("deep", len(labels)), strict=True))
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
    top.set_title("A 1000-iteration random walk without reset (the notebook's pre-fill)")
    top.legend(fontsize=7, frameon=True)
    bottom.set_ylim(-6.5, 6.5)
    bottom.set_ylabel(f"Change per iteration,\nin steps of {quantum:.3g} (clipped at ±6)")
    bottom.set_xlabel("Iteration")
    fig.tight_layout()
    return fig, pd.concat(rows, ignore_index=True)


def episode_logs(
    logs: Mapping[str, np.ndarray], episodes: int = 120, cap: int | Mapping[str, int] = 2000
) -> tuple[plt.Figure, pd.DataFrame]:
    """The first episodes of DQN training logs: the authors' and each seed's of a scenario.

    One row of panels per log: each episode's length as a bar (zero-reward episodes, one
    iteration long, marked below the axis), the cap dashed.

    Args:
        logs: label -> episode lengths in order (a zero-reward episode has length 1).
        episodes: how many first episodes to draw.
        cap: the iteration cap, or label -> each log's cap.
    """
    setup()
    labels = list(logs)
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
        rows.append(pd.DataFrame({"log": label, "episode": ep, "length": n, "zero": zero}))
    axes[-1, 0].set_xlabel("Episode (red ticks: zero-reward episodes)")
    fig.suptitle("Episode lengths of the authors' DQN configuration (2×40 ReLU, γ 0.9, α 0.7)")
    fig.tight_layout()
    return fig, pd.concat(rows, ignore_index=True)
