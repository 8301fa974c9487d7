"""The authors' output as evidence: where their one value falls among a world's seeds,
fingerprint by fingerprint, and how the log's fingerprints move with a world's variant."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from replication.outputs.figures import style

#: A censored value (not seen within the run) is drawn at the top of its panel.
CENSORED_AT = 1.04


def log_fingerprints_by_variant(
    logs: pd.DataFrame,
    authors: Mapping[str, float],
    names: Sequence[str],
    what: Mapping[str, str] | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """Per log fingerprint, each variant's per-seed values (dots; censored ones, an event
    not seen within the run, on a line at the top marked "never") and the authors' value
    (a red line).

    Args:
        logs: :func:`replication.paper.match.log_values` rows (``variant``, ``seed`` and a
            column per fingerprint).
        authors: fingerprint -> the authors' value.
        names: the fingerprints drawn, one panel each.
        what: fingerprint -> a panel title (default: its name).

    Returns:
        ``(figure, data)``: the values drawn (scenario, variant, seed, fingerprint, value).
    """
    style.setup()
    variants = list(dict.fromkeys(logs["variant"]))
    n = len(names)
    cols = min(3, n)
    rows_ = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(3.4 * cols, 2.6 * rows_ + 0.9), squeeze=False)
    rng = np.random.default_rng(0)  # the jitter of the dots only
    out = []
    for ax, name in zip(axes.flat, names, strict=False):
        finite = logs[name].replace([np.inf], np.nan).dropna()
        top = max(float(finite.max()) if len(finite) else 1.0, authors[name]) * CENSORED_AT
        for i, variant in enumerate(variants):
            v = logs.loc[logs["variant"] == variant, name].to_numpy(dtype=float)
            v = v[~np.isnan(v)]
            drawn = np.where(np.isinf(v), top, v)
            x = i + rng.uniform(-0.18, 0.18, len(v))
            ax.plot(x, drawn, ".", ms=4, alpha=0.6, color="#4c72b0")
            out.append(pd.DataFrame({"variant": variant, "fingerprint": name, "value": v}))
        ax.axhline(authors[name], color="#c44e52", lw=1.2, label="the authors")
        if not len(finite) and not np.isinf(logs[name]).any():
            ax.text(
                0.5,
                0.5,
                "not measured: the logs are too short",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=7,
                color="0.4",
            )
        if logs[name].map(lambda x: x == np.inf).any():
            ax.axhline(top, color="0.6", lw=0.6, ls=":")
            ax.text(len(variants) - 0.5, top, "never", fontsize=6, va="bottom", ha="right")
        ax.set_xticks(range(len(variants)), [_short(v) for v in variants], fontsize=6, rotation=20)
        ax.set_title(textwrap.fill((what or {}).get(name, name), 34), fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=6, loc="best")
    scenario = str(logs["scenario"].iloc[0]) if "scenario" in logs else variants[0].split(",")[0]
    fig.suptitle(
        style.title(
            "The DQN log's fingerprints, per seed, beside the authors' one run",
            details=(f"2×40 recipe · {scenario} and its variants",),
        ),
        fontsize=9,
    )
    fig.tight_layout()
    data = pd.concat(out, ignore_index=True)
    data.insert(0, "scenario", scenario)
    return fig, data


def _short(variant: str) -> str:
    """A variant label for a tick: what it changes (``+2 steps``)."""
    change = variant.split(", ", 1)[1] if ", " in variant else variant
    return change.replace("network iterations ", "network ")
