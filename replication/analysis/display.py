"""How a value is written in tables and text (the report, interval descriptions)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def fmt(x: Any) -> str:
    """``0.7``, ``1750``, ``True``, ``never`` (+inf: an event not seen), ``—`` (NaN)."""
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if math.isnan(x):
            return "—"
        if math.isinf(x):
            return "never" if x > 0 else "−∞"
        return f"{x:.4g}"
    if isinstance(x, tuple):
        return "(" + ", ".join(fmt(v) for v in x) + ")"
    if isinstance(x, list):
        return ", ".join(fmt(v) for v in x)
    return str(x)


def summarise(values: tuple) -> str:
    """A long tuple as ``10 values -200 … 200``; a short one as :func:`fmt` writes it."""
    if len(values) > 4:
        return f"{len(values)} values {fmt(values[0])} … {fmt(values[-1])}"
    return fmt(values)
