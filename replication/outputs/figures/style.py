"""The figures' house style, their titles, and how a figure and its data are saved.

Every figure is saved as PNG and PDF under ``results/figures/`` with the data drawn in it
beside it (``<name>.csv``, and ``<name>.seeds.parquet`` for per-seed data), so restyling
a figure never reruns anything. Every figure names the scenario it was drawn from, in its
title and in a ``scenario`` column of every table written beside it: :func:`save`
refuses a figure that does not.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from IPython.display import Image, display  # noqa: E402

from replication import files, paths  # noqa: E402
from replication.validation import ReplicationError, fail  # noqa: E402

#: The ``scenario`` of the authors' own printed output (their Gazebo run, not a scenario).
AUTHORS = "authors"
#: Separates the parts of a title: ``Fig. 7 · Rewards vs Episodes``.
SEP = " · "
#: Block colours of the diagrams: controller, plant, sensor.
CONTROLLER_COLOUR, PLANT_COLOUR, SENSOR_COLOUR = "#f6e3c7", "#dbe8f6", "#e0f0d8"
#: The dashed line of a cap or a limit.
LIMIT_COLOUR = "0.3"
#: Greek names of the hue columns in legends and panel titles.
HUE_NAMES = {"alpha": "α", "gamma": "γ"}
#: The learner kinds as the figures write them.
KIND_NAMES = {"qlearning": "Q-learning", "dqn": "DQN"}


class FigureError(ReplicationError):
    """A figure that would not say what it shows (its scenario missing from its title or
    from its data)."""

    what = "figure field"


def setup() -> None:
    """The house style: seaborn whitegrid, paper context, Agg backend."""
    matplotlib.use("Agg")
    sns.set_theme(style="whitegrid", context="paper", font_scale=1.1)


def palette(n: int) -> list:
    """``n`` distinct colours (seaborn ``deep``)."""
    return sns.color_palette("deep", n)


# --- labels ----------------------------------------------------------------------------
def hue_label(v) -> str:
    """A parameter value as a label: ``0.7``, ``40x40``."""
    return f"{v:g}" if isinstance(v, (float, np.floating)) else str(v)


def display_label(text: str) -> str:
    """A label as a figure prints it: ``5 deg`` as ``5°`` (scenario and ablation names
    spell degrees out; figures print the sign)."""
    return re.sub(r"(\d)\s*deg\b", r"\1°", str(text))


def curve_label(levels: Sequence, hue: str, name: str | None = None) -> str:
    """``α 0.7``, or for identical runs ``α 0.65 = 0.7 = 0.8, identical runs``."""
    name = name or HUE_NAMES.get(hue, hue)
    values = " = ".join(hue_label(v) for v in sorted(levels))
    return f"{name} {values}" + (", identical runs" if len(levels) > 1 else "")


def network_text(hidden: str) -> str:
    """Hidden widths as the paper writes them: ``40x40`` -> ``2×40``, ``40x20`` -> ``40×20``."""
    widths = [w for w in str(hidden).split("x") if w]
    if len(widths) > 1 and len(set(widths)) == 1:
        return f"{len(widths)}×{widths[0]}"
    return "×".join(widths)


def _one(table: pd.DataFrame, column: str):
    values = table[column].dropna().unique() if column in table else []
    return values[0] if len(values) == 1 else None


def learner_text(table: pd.DataFrame) -> str:
    """The one learner of a table, e.g. ``DQN 2×40, γ 0.9`` or ``Q-learning, γ 0.999``
    (empty if the table holds several)."""
    kind, gamma = _one(table, "kind"), _one(table, "gamma")
    if kind is None:
        return ""
    text = KIND_NAMES.get(kind, str(kind))
    hidden = _one(table, "hidden")
    if kind == "dqn" and hidden:
        text += f" {network_text(hidden)}"
    return text + (f", γ {gamma:g}" if gamma is not None else "")


def scenarios_of(table: pd.DataFrame) -> list[str]:
    """The table's scenario names in order of appearance (with their overrides, if one
    set of overrides is shared by all rows: ``gazebo (command_hold=0)``)."""
    if "scenario" not in table:
        return []
    names = [str(s) for s in dict.fromkeys(table["scenario"].dropna())]
    over = _one(table, "overrides") if "overrides" in table else None
    if len(names) == 1 and over:
        return [f"{names[0]} ({over})"]
    return names


def title(*parts: str | None, details: Iterable[str | None] = ()) -> str:
    """A figure's title: the non-empty ``parts`` joined by ``·`` on the first line (e.g.
    the paper's figure number and caption), the non-empty ``details`` on the second
    (e.g. the learner and the scenario)."""
    first = SEP.join(p for p in parts if p)
    second = SEP.join(d for d in details if d)
    return first + (f"\n{second}" if second else "")


def title_texts(fig: plt.Figure) -> str:
    """Every title of a figure (its suptitle and each panel's), one text."""
    texts = [fig.get_suptitle()]
    texts += [ax.get_title(loc) for ax in fig.axes for loc in ("left", "center", "right")]
    return "\n".join(t for t in texts if t)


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


# --- saving ----------------------------------------------------------------------------
def _named(tables: dict[str, pd.DataFrame], scenario: str | None) -> dict[str, pd.DataFrame]:
    """Each table with a ``scenario`` column (``scenario`` where it has none)."""
    out = {}
    for kind, t in tables.items():
        if "scenario" not in t:
            if scenario is None:
                fail(
                    FigureError,
                    "scenario",
                    None,
                    f"a scenario column in the {kind} table, or save(..., scenario=<name>)",
                )
            t = t.copy()
            t.insert(0, "scenario", scenario)
        out[kind] = t
    return out


def check_titled(fig: plt.Figure, names: Iterable[str]) -> None:
    """Raises :class:`FigureError` unless every scenario in ``names`` is in a title."""
    names = [n for n in dict.fromkeys(names) if n]
    text = title_texts(fig)
    missing = [n for n in names if n not in text]
    if missing:
        fail(FigureError, "title", text, f"a title naming every scenario drawn ({missing})")


def save(
    fig: plt.Figure,
    name: str,
    data: pd.DataFrame | None = None,
    seeds: pd.DataFrame | None = None,
    directory: str | Path | None = None,
    scenario: str | None = None,
) -> dict[str, Path]:
    """Writes ``name.png``, ``name.pdf`` and the figure's data beside them.

    Args:
        fig: the figure (closed after saving).
        name: file stem, e.g. ``fig4_qlearning``.
        data: the plotted summary, written as ``name.csv``.
        seeds: per-seed data, written as ``name.seeds.parquet``.
        directory: default ``results/figures``.
        scenario: the scenario, for tables without a ``scenario`` column.

    Returns:
        kind -> path of every file written (``png``, ``pdf``, ``csv``, ``seeds``).

    Raises:
        FigureError: before anything is written, if a table has no ``scenario`` column
            and ``scenario`` is not given (or there is no table and no ``scenario``), or
            if a scenario drawn is not in a title.
    """
    given = {k: t for k, t in (("csv", data), ("seeds", seeds)) if t is not None}
    try:
        if not given and not scenario:
            fail(FigureError, "scenario", None, "the scenario of a figure without data")
        tables = _named(given, scenario)
        drawn = [str(s) for t in tables.values() for s in t["scenario"].dropna().unique()]
        check_titled(fig, [*drawn, *([scenario] if scenario else [])])
    except FigureError:
        plt.close(fig)
        raise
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
    if "csv" in tables:
        out["csv"] = files.write_table(tables["csv"], d / f"{name}.csv")
    if "seeds" in tables:
        out["seeds"] = files.write_table(tables["seeds"], d / f"{name}.seeds.parquet")
    return out


def show(
    fig: plt.Figure,
    name: str,
    data: pd.DataFrame | None = None,
    seeds: pd.DataFrame | None = None,
    scenario: str | None = None,
) -> None:
    """:func:`save`, then display the PNG (in a notebook; a no-op elsewhere)."""
    display(Image(filename=save(fig, name, data, seeds, scenario=scenario)["png"]))


def fmt_share(x: float) -> str:
    """A share as the figures write it: ``0.97``; NaN as ``–``."""
    return "–" if x is None or math.isnan(x) else f"{x:.2f}"
