"""Final performance over seeds, beside each learning-curve figure: the interquartile
mean of the seeds' final scores with its stratified-bootstrap 95 % interval, each seed's
score as a dot (the per-seed view: where seeds split, the dots show it), and the
performance profile (:func:`replication.analysis.curves.final_summary`, rliable).

A seed's final score is its share of full-length episodes among its last 100: the
measure behind "learn" (>= 0.9, :func:`replication.analysis.measures.learned`), drawn
as a dashed line.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from replication.analysis import curves, measures
from replication.outputs.figures import style
from replication.outputs.figures.curves import learn_text, one_run_per_panel, one_scenario

SCORE_TEXT = f"final score: share of full-length episodes among the last {measures.LEARNED_WINDOW}"


#: The columns of an estimate in the data written beside a final-performance figure.
ESTIMATE_COLUMNS = ("value", "ci_lo", "ci_hi", "n_seeds", "learned", "reached")


def _tidy(summary: pd.DataFrame, profile: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """The IQM rows and the profile rows as one table, one estimate a row: columns
    ``*by, scenario, statistic`` (``iqm`` or ``profile``), ``tau, value, ci_lo, ci_hi,
    n_seeds, learned, reached``."""
    keys = [*by, *(["scenario"] if "scenario" in summary and "scenario" not in by else [])]
    iqm = summary.rename(columns={"iqm": "value", "iqm_lo": "ci_lo", "iqm_hi": "ci_hi"})
    iqm = iqm.assign(statistic="iqm", tau=np.nan)
    columns = [*keys, "statistic", "tau", *ESTIMATE_COLUMNS]
    if profile.empty:
        return iqm[columns].reset_index(drop=True)
    prof = profile.rename(columns={"share": "value", "share_lo": "ci_lo", "share_hi": "ci_hi"})
    counts = summary[[*keys, "n_seeds", "learned", "reached"]]
    prof = prof.merge(counts, on=keys, how="left").assign(statistic="profile")
    return pd.concat([iqm[columns], prof[columns]], ignore_index=True)


def _learned_line(ax: plt.Axes) -> None:
    """The score from which a seed learned, dashed and labelled."""
    share = measures.LEARNED_SHARE
    ax.axvline(share, color=style.LIMIT_COLOUR, ls="--", lw=0.8)
    ax.text(
        share,
        0.01,
        f"learn ≥ {share:g} ",
        transform=ax.get_xaxis_transform(),
        ha="right",
        va="bottom",
        fontsize=7,
        color=style.LIMIT_COLOUR,
    )
    ax.set_xlim(-0.03, 1.03)


def _interval_panel(
    ax, rows: pd.DataFrame, outcomes: list[np.ndarray], ys: Sequence[float], colours
) -> None:
    """Horizontal intervals at heights ``ys``: IQM (a tick), 95 % CI (the bar), each seed
    (dots), and ``k of n seeds learn`` at the right."""
    rng = np.random.default_rng(0)  # the dots' vertical jitter only
    for y, (_, r), scores, colour in zip(ys, rows.iterrows(), outcomes, colours, strict=True):
        ax.plot(
            [r["iqm_lo"], r["iqm_hi"]],
            [y, y],
            color=colour,
            lw=6,
            alpha=0.45,
            solid_capstyle="butt",
        )
        ax.plot([r["iqm"]], [y], marker="|", ms=16, mew=2, color=colour)
        jitter = rng.uniform(-0.18, 0.18, len(scores))
        ax.plot(scores, y + jitter, "o", ms=3.2, mfc="white", mec="0.15", mew=0.7, zorder=4)
        ax.text(1.06, y, learn_text(int(r["learned"]), int(r["n_seeds"])), va="center", fontsize=7)
    _learned_line(ax)
    ax.set_xlabel(SCORE_TEXT, fontsize=8)


def _row_labels(ax, labels: Sequence[str], colours) -> None:
    ys = np.arange(len(labels))[::-1]
    ax.set_yticks(ys, labels, fontsize=8)
    for tick, colour in zip(ax.get_yticklabels(), colours, strict=True):
        tick.set_color(colour)
    ax.set_ylim(-0.6, len(labels) - 0.4)


def _profile_panel(ax, profile: pd.DataFrame, keys: list[dict], labels, colours) -> None:
    for where, label, colour in zip(keys, labels, colours, strict=True):
        p = profile
        for k, v in where.items():
            p = p[p[k] == v]
        ax.fill_between(
            p["tau"], p["share_lo"], p["share_hi"], step="post", color=colour, alpha=0.12, lw=0
        )
        ax.step(p["tau"], p["share"], where="post", color=colour, lw=1.4, label=label)
    _learned_line(ax)
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("τ (final score)", fontsize=8)
    ax.set_ylabel("share of seeds with final score > τ", fontsize=8)
    ax.set_title("performance profile, 95 % CI (colours as on the left)", fontsize=9)


def final_scores(
    table: pd.DataFrame,
    hue: str = "alpha",
    title: str = "Final performance",
    hue_name: str | None = None,
    figure: str | None = None,
    scenario: str | None = None,
) -> tuple[plt.Figure, pd.DataFrame, pd.DataFrame]:
    """Final performance of each curve of :func:`~replication.outputs.figures.curves.rewards_vs_episodes`:
    left, the IQM of its seeds' final scores with a 95 % stratified-bootstrap interval and
    each seed's score; right, the performance profile. Identical runs are one row.

    Returns:
        ``(figure, estimates, per_seed)``: the IQM and profile estimates of every level
        (:func:`_tidy`), and each seed's outcome
        (:func:`replication.analysis.curves.seed_outcomes`).
    """
    style.setup()
    name = one_scenario(table, scenario)
    if "scenario" not in table:
        table = table.assign(scenario=name)
    summary, profile, outcomes = curves.final_summary(table, [hue])
    groups = curves.identical_levels(table, hue)
    labels = [style.curve_label(g, hue, hue_name) for g in groups]
    colours = style.palette(len(groups))
    rows = pd.concat([summary[summary[hue] == g[0]] for g in groups])
    scores = [outcomes.loc[outcomes[hue] == g[0], "final_score"].to_numpy() for g in groups]
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(10.5, 1.1 + 0.55 * max(len(groups), 4)), width_ratios=(1.25, 1)
    )
    _interval_panel(left, rows, scores, np.arange(len(groups))[::-1], colours)
    _row_labels(left, labels, colours)
    left.set_title("IQM over seeds, 95 % CI; dots: each seed", fontsize=9)
    _profile_panel(right, profile, [{hue: g[0]} for g in groups], labels, colours)
    details = (style.learner_text(table), name)
    fig.suptitle(style.title(figure, title, details=details))
    fig.tight_layout()
    return fig, _tidy(summary, profile, [hue]), outcomes


def final_scores_grid(
    table: pd.DataFrame, row: str, col: str, title: str = "Final performance"
) -> tuple[plt.Figure, pd.DataFrame, pd.DataFrame]:
    """Final performance per ``row`` value (a panel each, e.g. a learner) and ``col``
    value (a line each, e.g. a scenario variant): the IQM of the seeds' final scores with
    its 95 % stratified-bootstrap interval, each seed's score, and ``k of n seeds learn``.
    (No performance profiles here: ten step lines of five seeds each would hide one
    another; the dots show the same scores.)

    Returns:
        ``(figure, estimates, per_seed)`` as :func:`final_scores`.
    """
    style.setup()
    table = one_run_per_panel(table, row, col)
    summary, profile, outcomes = curves.final_summary(table, [row, col], profiles=False)
    panels = list(dict.fromkeys(table[row]))
    lines = list(dict.fromkeys(table[col]))
    height = {v: len(lines) - 1 - k for k, v in enumerate(lines)}
    fig, axes = plt.subplots(
        1,
        len(panels),
        figsize=(2.6 + 3.4 * len(panels), 1.2 + 0.32 * len(lines)),
        squeeze=False,
        sharey=True,
    )
    for ax, p, colour in zip(axes[0], panels, style.palette(len(panels)), strict=True):
        rows = summary[summary[row] == p]
        mine = outcomes[outcomes[row] == p]
        scores = [mine.loc[mine[col] == v, "final_score"].to_numpy() for v in rows[col]]
        ys = [height[v] for v in rows[col]]
        _interval_panel(ax, rows, scores, ys, [colour] * len(rows))
        ax.set_title(str(p), fontsize=9)
    _row_labels(axes[0][0], [style.display_label(v) for v in lines], ["0.15"] * len(lines))
    details = (", ".join(style.scenarios_of(table)), "IQM over seeds, 95 % CI; dots: each seed")
    fig.suptitle(style.title(title, details=details))
    fig.tight_layout()
    return fig, _tidy(summary, profile, [row, col]), outcomes
