"""Learning curves: Figs. 4, 6 and 7 (:func:`rewards_vs_episodes`) and the same per
learner and scenario variant (:func:`rewards_grid`). The numbers are
:mod:`replication.analysis.curves`'; titles and axes are the paper's ("Rewards vs
Episodes", "Episodes", "Rewards").

Every curve says how many of its seeds *learn* (>= 90 % of their last 100 episodes
full-length, :func:`replication.analysis.measures.learned`, the report's measure) and,
a different count, how many reach the cap at least once. The moving average is the
authors' (:func:`replication.analysis.measures.moving_average`: the point at episode ``e``
averages episodes ``e ... e + 99``).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd

from replication.analysis import curves, measures
from replication.outputs.figures import style
from replication.validation import fail

AUTHORS_MOVING_AVERAGE = curves.AUTHORS_MOVING_AVERAGE


def learn_text(k: int, n: int) -> str:
    """``k of n seeds learn`` (:func:`replication.analysis.measures.learned`)."""
    return f"{k} of {n} seed{'s' if n != 1 else ''} learn{'s' if n == 1 else ''}"


def reach_text(k: int, n: int, cap: float | None) -> str:
    """``k of n reach <cap> at least once`` (``the cap`` if the cap is unknown)."""
    top = f"{cap:g}" if cap is not None else "the cap"
    return f"{k} of {n} reach{'es' if n == 1 else ''} {top} at least once"


def outcome_lines(table: pd.DataFrame, cap: float | None) -> tuple[str, str]:
    """One curve's ``(learn_text, reach_text)``."""
    return learn_text(*curves.learned_count(table)), reach_text(*curves.reached_count(table), cap)


def learned_note(table: pd.DataFrame, cap: float | None) -> str:
    """What "learn" means, for a figure's foot (runs shorter than the window are judged
    on all their episodes)."""
    full = f" ({cap:g} iterations)" if cap is not None else ""
    share = f"learn: ≥ {measures.LEARNED_SHARE * 100:.0f} %"
    window = measures.LEARNED_WINDOW
    episodes = int(table.groupby("seed")["episode"].nunique().max()) if len(table) else 0
    if episodes < window:
        return f"{share} of all {episodes} episodes full-length{full} (runs shorter than {window})"
    return f"{share} of the last {window} episodes full-length{full}"


def moving_average_text(window: int) -> str:
    """What a smoothed point is, for a legend."""
    return f"moving average: the point at episode e is the mean of episodes e … e+{window - 1}"


def one_scenario(table: pd.DataFrame, scenario: str | None) -> str:
    """The one scenario a figure draws: the table's, else ``scenario``."""
    names = style.scenarios_of(table)
    if len(names) > 1:
        fail(style.FigureError, "scenario", names, "one scenario per figure (rewards_grid)")
    if not names and not scenario:
        fail(style.FigureError, "scenario", None, "a scenario column or scenario=<name>")
    return names[0] if names else str(scenario)


def one_run_per_panel(table: pd.DataFrame, row: str, col: str) -> pd.DataFrame:
    """The table with one run per (row, col, seed): a run listed under two scenario names
    in one panel (e.g. ``paper`` and ``learnable`` with the paper's command hold, whose
    runs are identical) is kept once, under the first."""
    return table.drop_duplicates([row, col, "seed", "episode"])


def _rows(summary: pd.DataFrame, **where) -> pd.DataFrame:
    mask = pd.Series(True, index=summary.index)
    for k, v in where.items():
        mask &= summary[k] == v
    return summary[mask]


def _raw_panel(ax: plt.Axes, sub: pd.DataFrame, colour, window: int) -> None:
    """One curve's raw rewards: the per-episode median over seeds in a light line and each
    seed's authors' moving average on top."""
    raw = curves.per_seed_curves(sub)
    ax.plot(raw.index, raw.median(axis=1), color=colour, alpha=0.3, lw=0.5, zorder=1)
    smooth = curves.per_seed_curves(sub, moving_average=window)
    for s in smooth.columns:
        line = smooth[s].dropna()
        ax.plot(line.index, line.to_numpy(), color=colour, lw=1.1, alpha=0.95, zorder=3)


def _drawn(summary: pd.DataFrame, split: bool) -> str:
    """What :func:`_summary_curve` draws for one curve."""
    if summary.empty:
        return "no point: runs shorter than the window"
    return "each seed" if split else "IQM, 95 % CI"


def _summary_curve(
    ax: plt.Axes,
    summary: pd.DataFrame,
    per_seed: pd.DataFrame,
    split: bool,
    colour,
    label: str | None,
) -> None:
    """One smoothed curve: each seed's line if the seeds split, else the IQM over seeds
    with its 95 % interval and the seeds faint."""
    if summary.empty:
        ax.plot([], [], color=colour, label=label)
        return
    if split:
        for i, (_, s) in enumerate(per_seed.groupby("seed")):
            ax.plot(s["episode"], s["value"], color=colour, lw=1.1, label=label if i == 0 else None)
        return
    for _, s in per_seed.groupby("seed"):
        ax.plot(s["episode"], s["value"], color=colour, alpha=0.18, lw=0.6)
    ax.fill_between(
        summary["episode"], summary["iqm_lo"], summary["iqm_hi"], color=colour, alpha=0.25, lw=0
    )
    ax.plot(summary["episode"], summary["iqm"], color=colour, lw=1.6, label=label)


def _finish(ax: plt.Axes, cap: float | None) -> None:
    if cap is not None:
        ax.axhline(cap, color=style.LIMIT_COLOUR, ls="--", lw=0.8, zorder=2)
        ax.set_ylim(-0.04 * cap, 1.1 * cap)
    ax.set_xlim(left=0)


def _raw_legend(fig: plt.Figure, table: pd.DataFrame, window: int, cap: float | None) -> None:
    handles = [
        plt.Line2D([], [], color="0.3", alpha=0.35, lw=0.8),
        plt.Line2D([], [], color="0.3", lw=1.2),
    ]
    labels = [
        "median over seeds, per episode",
        f"each seed, {window}-episode moving average (mean of episodes e … e+{window - 1})",
    ]
    height = fig.get_figheight()
    fig.legend(
        handles,
        labels,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.18 / height),
        ncol=2,
        frameon=False,
        fontsize=8,
    )
    note = learned_note(table, cap)
    fig.text(0.5, 0.04 / height, note, ha="center", va="bottom", fontsize=7.5)


def _as_run(table, hue, groups, labels, window, cap, suptitle) -> plt.Figure:
    fig, axes = plt.subplots(
        1,
        len(groups),
        figsize=(max(5.6, 3.6 * len(groups) + 0.6), 3.8),
        squeeze=False,
        sharey=True,
    )
    for ax, group, colour, label in zip(
        axes[0], groups, style.palette(len(groups)), labels, strict=True
    ):
        sub = table[table[hue] == group[0]]
        _raw_panel(ax, sub, colour, window)
        _finish(ax, cap)
        learn, reach = outcome_lines(sub, cap)
        ax.set_title(f"{label}\n{learn}\n{reach}", fontsize=9)
        ax.set_xlabel("Episodes")
    axes[0][0].set_ylabel("Rewards")
    fig.suptitle(suptitle)
    _raw_legend(fig, table, window, cap)
    fig.tight_layout(rect=(0, 0.6 / fig.get_figheight(), 1, 1))
    return fig


def _smoothed(table, hue, groups, labels, summary, per_seed, window, cap, suptitle):
    fig, ax = plt.subplots(figsize=(7.2, 4.8))
    for group, colour, label in zip(groups, style.palette(len(groups)), labels, strict=True):
        sub = table[table[hue] == group[0]]
        split = curves.seeds_split(sub, cap)
        rows, seeds = _rows(summary, **{hue: group[0]}), _rows(per_seed, **{hue: group[0]})
        learn, reach = outcome_lines(sub, cap)
        text = f"{label}: {learn}, {reach}; {_drawn(rows, split)}"
        _summary_curve(ax, rows, seeds, split, colour, text)
    _finish(ax, cap)
    if summary.empty:  # nothing drawn: the axis still spans the runs
        ax.set_xlim(0, max(int(table["episode"].max()), 1))
    handles, texts = ax.get_legend_handles_labels()
    ax.legend(
        handles,
        texts,
        frameon=True,
        fontsize=7.5,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncol=1,
        title=f"{moving_average_text(window)}\n{learned_note(table, cap)}",
        title_fontsize=7.5,
    )
    ax.set_title(suptitle)
    ax.set_xlabel("Episodes")
    ax.set_ylabel(f"Rewards ({window}-episode moving average)")
    fig.tight_layout()
    return fig


def rewards_vs_episodes(
    table: pd.DataFrame,
    hue: str = "alpha",
    title: str = "Rewards vs Episodes",
    moving_average: int | None = None,
    hue_name: str | None = None,
    cap: int | None = None,
    window: int = AUTHORS_MOVING_AVERAGE,
    figure: str | None = None,
    scenario: str | None = None,
) -> tuple[plt.Figure, pd.DataFrame, pd.DataFrame]:
    """Rewards vs episodes of one scenario, one colour per ``hue`` value; identical runs
    drawn once, labelled so (``α 0.65 = 0.7 = 0.8, identical runs``).

    * As run (``moving_average`` None): small multiples, one panel per curve, each with
      the per-episode median over seeds in a light line and each seed's ``window``-episode
      moving average on top.
    * Smoothed (``moving_average``, the authors' figure): the curves overlaid, each as the
      IQM over seeds with a 95 % stratified-bootstrap interval -- or, where the seeds split
      into groups (:func:`replication.analysis.curves.seeds_split`), as each seed's line.

    Args:
        table: a tidy sweep table (``episode``, ``seed``, ``return``, ``truncated`` and
            ``hue``) of one scenario.
        hue: the config column that tells the curves apart (``alpha`` in the paper).
        title: the paper's caption.
        moving_average: smooth each seed with the authors' moving average first.
        hue_name: name of ``hue`` in labels (default: Greek for alpha/gamma).
        cap: the episode cap (the maximum reward), drawn dashed (default: the table's
            ``max_iterations``).
        window: the as-run panels' moving average.
        figure: the paper's figure number (``Fig. 4``), put before the caption.
        scenario: the scenario, if the table has no ``scenario`` column.

    Returns:
        ``(figure, summary, per_seed)``: the summary of every level (identical or not) and
        the per-seed data drawn (:func:`replication.analysis.curves.curve_stats`).
    """
    style.setup()
    name = one_scenario(table, scenario)
    if "scenario" not in table:
        table = table.assign(scenario=name)
    summary, per_seed = curves.curve_stats(table, [hue], moving_average=moving_average)
    cap = curves.cap_of(table, cap)
    groups = curves.identical_levels(table, hue)
    labels = [style.curve_label(g, hue, hue_name) for g in groups]
    suptitle = style.title(figure, title, details=(style.learner_text(table), name))
    if moving_average is None:
        fig = _as_run(table, hue, groups, labels, window, cap, suptitle)
    else:
        fig = _smoothed(
            table, hue, groups, labels, summary, per_seed, moving_average, cap, suptitle
        )
    return fig, summary, per_seed


def _grid_panel(
    ax, sub, colour, moving_average, window, top
) -> tuple[str, pd.DataFrame, pd.DataFrame]:
    """One panel of :func:`rewards_grid`: its drawing, and what it says it drew."""
    s, p = curves.curve_stats(sub, [], moving_average=moving_average)
    if moving_average is None:
        _raw_panel(ax, sub, colour, window)
        drawn = ""
    else:
        split = curves.seeds_split(sub, top)
        _summary_curve(ax, s, p, split, colour, None)
        drawn = f"\n{_drawn(s, split)}"
    _finish(ax, top)
    if s.empty:  # nothing drawn: the axis still spans the runs
        ax.set_xlim(0, max(int(sub["episode"].max()), 1))
    return drawn, s, p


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
    :func:`rewards_vs_episodes` draws it, with how many seeds learn and how many reach
    the cap at least once. More than ``max_columns`` values of ``col`` and fewer of
    ``row``: the two are swapped, so the grid grows down, not wide. The title names every
    scenario drawn; the data carry ``row``, ``col`` and ``scenario``."""
    style.setup()
    table = one_run_per_panel(table, row, col)
    if table[col].nunique() > max_columns and table[row].nunique() < table[col].nunique():
        row, col = col, row
    rows, cols = list(dict.fromkeys(table[row])), list(dict.fromkeys(table[col]))
    fig, axes = plt.subplots(
        len(rows),
        len(cols),
        figsize=(3.2 * len(cols), 2.8 * len(rows) + 0.7),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    summaries, seeds = [], []
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            ax = axes[i][j]
            sub = table[(table[row] == r) & (table[col] == c)]
            if sub.empty:
                ax.set_visible(False)
                continue
            top = curves.cap_of(sub, cap)
            drawn, s, p = _grid_panel(
                ax, sub, style.palette(len(rows))[i], moving_average, window, top
            )
            for frame in (s, p):
                for name, value in ((col, c), (row, r)):
                    if name not in frame:
                        frame.insert(0, name, value)
            summaries.append(s)
            seeds.append(p)
            learn, reach = outcome_lines(sub, top)
            ax.set_title(f"{style.display_label(c)}\n{learn}\n{reach}{drawn}", fontsize=8)
            ax.set_xlabel("Episodes" if i == len(rows) - 1 else "")
            ax.set_ylabel(f"{style.display_label(r)}\nRewards" if j == 0 else "", fontsize=8)
    style.show_tick_labels_of_every_column(axes)
    smoothing = f" ({moving_average}-episode moving average)" if moving_average else ""
    fig.suptitle(style.title(title + smoothing, details=(", ".join(style.scenarios_of(table)),)))
    height = fig.get_figheight()  # the title's and the legend's room in inches, however tall
    top = 1 - 0.6 / height
    if moving_average is None:
        _raw_legend(fig, table, window, curves.cap_of(table, cap))
        fig.tight_layout(rect=(0, 0.6 / height, 1, top))
    else:
        note = f"{moving_average_text(moving_average)}; {learned_note(table, curves.cap_of(table, cap))}"
        fig.text(0.5, 0.04 / height, note, ha="center", va="bottom", fontsize=7.5)
        fig.tight_layout(rect=(0, 0.3 / height, 1, top))
    return fig, pd.concat(summaries, ignore_index=True), pd.concat(seeds, ignore_index=True)
