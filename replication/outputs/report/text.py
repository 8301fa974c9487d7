"""How the report writes: Markdown tables of one value per cell, numbers at three
significant figures, prose in lines a reader can follow."""

from __future__ import annotations

import math
import textwrap
from typing import Any

import numpy as np
import pandas as pd

from replication.analysis.display import fmt

#: Prose is wrapped at this width; no line of the report but a table row is longer.
WIDTH = 100


def num(x: Any) -> str:
    """A number at 3 significant figures (``0.000434``, ``1.71``, ``122``, ``1.5e+03``
    only where 3 figures need it), ``never`` for +inf, ``—`` for NaN; else :func:`fmt`."""
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (float, np.floating, int, np.integer)):
        return fmt(x)
    x = float(x)
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "never" if x > 0 else "−∞"
    if x == int(x) and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.3g}"


def share(k: int, n: int) -> str:
    """``11/60``."""
    return f"{int(k)}/{int(n)}"


def interval(lo: float, hi: float, percent: bool = False) -> str:
    """``[0.106, 0.299]`` or ``[11 %, 30 %]``."""
    if percent:
        return f"[{100 * lo:.0f} %, {100 * hi:.0f} %]"
    return f"[{num(lo)}, {num(hi)}]"


def table(df: pd.DataFrame) -> str:
    """A DataFrame as a GitHub Markdown table, a value per cell (``|`` escaped)."""
    cols = list(df.columns)
    out = ["| " + " | ".join(map(str, cols)) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in df.itertuples(index=False):
        cells = [num(v).replace("|", "\\|").replace("\n", " ") for v in row]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def para(*sentences: str) -> list[str]:
    """A paragraph wrapped at :data:`WIDTH`, then a blank line."""
    text = " ".join(s.strip() for s in sentences if s and s.strip())
    return [*textwrap.wrap(text, WIDTH, break_long_words=False, break_on_hyphens=False), ""]


def bullets(items: list[str]) -> list[str]:
    """A bullet list, each item wrapped at :data:`WIDTH` (continuations indented)."""
    out = []
    for item in items:
        lines = textwrap.wrap(item, WIDTH - 2, break_long_words=False, break_on_hyphens=False)
        out += [f"- {lines[0]}", *(f"  {line}" for line in lines[1:])]
    return [*out, ""]


def heading(level: int, title: str, anchor: str | None = None) -> list[str]:
    """A heading (with an HTML anchor to link to, if given), then a blank line."""
    mark = f'<a id="{anchor}"></a>' if anchor else ""
    return [f"{'#' * level} {title}{mark}", ""]
