"""The time series a recording logs: a rollout's scalars and a run's learning curve.

Each series has its own legend name and colour (:data:`SERIES`): no two lines of one plot
share a colour. A rollout's series go on the ``iteration`` and ``sim_time`` timelines, with
the pitch limit at each episode's ends and a marker at each episode's start; a learning
curve goes on ``episode``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
import rerun as rr

from replication.analysis import measures
from replication.outputs import scene

#: Rollout series: entity leaf -> (table column(s), legend name(s), colour(s)); no two
#: series drawn in one plot share a colour.
SERIES: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[tuple[int, int, int], ...]]] = {
    "pitch_deg": (("pitch_true_deg",), ("true pitch",), ((31, 119, 180),)),
    "pitch_reading": (("pitch_reading",), ("pitch reading",), ((127, 127, 127),)),
    "pitch_rate_deg_s": (("pitch_rate_deg_s",), ("pitch rate",), ((140, 86, 75),)),
    "command_m_s": (("command_m_s",), ("command",), ((255, 127, 14),)),
    "base_speed": (("base_speed",), ("base speed",), ((44, 160, 44),)),
    "reward": (("reward",), ("reward",), ((188, 189, 34),)),
    "wheel_speed": (
        ("wheel_speed_left", "wheel_speed_right"),
        ("left", "right"),
        ((148, 103, 189), (23, 190, 207)),
    ),
}
#: The episode-start markers in the pitch plot.
MARKER_COLOR = (40, 40, 40)


def q_colors(n: int) -> list[tuple[int, int, int]]:
    """``n`` colours from blue (the most negative action) to red (the most positive)."""
    lo, mid, hi = np.array([59, 76, 192]), np.array([170, 170, 170]), np.array([180, 4, 38])
    out = []
    for k in range(n):
        t = k / max(n - 1, 1)
        c = lo + (mid - lo) * (2 * t) if t < 0.5 else mid + (hi - mid) * (2 * t - 1)
        out.append(tuple(int(round(x)) for x in c))
    return out


def log_styles(
    rec: rr.RecordingStream, ent: str, limit: float, actions: Sequence[float] | None
) -> None:
    """A policy's series styles: legend names and colours, the limit lines, the markers."""
    for leaf, (_, names, colors) in SERIES.items():
        rec.log(
            f"{ent}/{leaf}", rr.SeriesLines(names=list(names), colors=list(colors)), static=True
        )
    rec.log(
        f"{ent}/pitch_limit_deg",
        rr.SeriesLines(
            names=[f"+{limit:.3g}° limit", f"-{limit:.3g}° limit"],
            colors=[scene.LIMIT_COLOR, scene.LIMIT_COLOR],
            widths=[1.0, 1.0],
        ),
        static=True,
    )
    rec.log(
        f"{ent}/episode_start",
        rr.SeriesPoints(
            names=["episode start"], colors=[MARKER_COLOR], markers=["down"], marker_sizes=[5.0]
        ),
        static=True,
    )
    if actions is not None:
        names = [f"v={a:g}" for a in actions]
        rec.log(
            f"{ent}/q_values",
            rr.SeriesLines(names=names, colors=q_colors(len(names))),
            static=True,
        )


def index(it: np.ndarray, t: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("iteration", sequence=it), rr.TimeColumn("sim_time", duration=t)]


def log_rollout_series(
    rec: rr.RecordingStream,
    ent: str,
    table: pd.DataFrame,
    it: np.ndarray,
    t: np.ndarray,
    episode: int,
    limit: float,
) -> None:
    """A rollout's scalars, its limit lines, its episode-start marker and its Q values."""
    idx = index(it, t)
    for leaf, (cols, _, _) in SERIES.items():
        values = table[list(cols)].to_numpy(dtype=np.float64)
        rec.send_columns(
            f"{ent}/{leaf}",
            indexes=idx,
            columns=rr.Scalars.columns(scalars=values if len(cols) > 1 else values[:, 0]),
        )
    n = len(table)
    rec.send_columns(
        f"{ent}/episode",
        indexes=idx,
        columns=rr.Scalars.columns(scalars=np.full(n, float(episode))),
    )
    ends = [0, n - 1] if n > 1 else [0]
    rec.send_columns(
        f"{ent}/pitch_limit_deg",
        indexes=index(it[ends], t[ends]),
        columns=rr.Scalars.columns(scalars=np.array([[limit, -limit]] * len(ends))),
    )
    rec.send_columns(
        f"{ent}/episode_start",
        indexes=index(it[:1], t[:1]),
        columns=rr.Scalars.columns(scalars=np.array([limit])),
    )
    if "q_values" in table.columns:
        q = np.stack([np.asarray(v, dtype=np.float64) for v in table["q_values"]])
        rec.send_columns(f"{ent}/q_values", indexes=idx, columns=rr.Scalars.columns(scalars=q))


def log_events(
    rec: rr.RecordingStream, ent: str, table: pd.DataFrame, it0: int, t0: float, episode: int, seed
) -> None:
    """A text log line at the episode's start and at its end."""
    last = table.iloc[-1]
    initial = table.attrs.get("initial_reading", math.nan)
    origin = f"seed {seed}" if seed is not None else "the session's next tilt"
    rec.set_time("iteration", sequence=int(it0))
    rec.set_time("sim_time", duration=float(t0))
    rec.log(
        f"{ent}/events",
        rr.TextLog(
            f"episode {episode} start ({origin}): initial reading {initial:.3f}", level="INFO"
        ),
    )
    end = "left the limit" if bool(last["terminated"]) else "reached the cap"
    rec.set_time("iteration", sequence=int(it0 + last["iteration"]))
    rec.set_time("sim_time", duration=float(t0 + last["time_s"]))
    rec.log(
        f"{ent}/events",
        rr.TextLog(
            f"episode {episode} end: {end} after {int(last['iteration'])} iterations "
            f"({float(last['time_s']):.3f} s)",
            level="WARN" if bool(last["terminated"]) else "INFO",
        ),
    )
    rec.reset_time()


#: One colour per seed (matplotlib's tab10), so a view's seeds never share one.
SEED_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]  # fmt: skip


def log_curve(
    rec: rr.RecordingStream, base: str, run: pd.DataFrame, seed: int, window: int
) -> None:
    """One run's return (and its moving average), length and epsilon on ``episode``."""
    color = [SEED_COLORS[seed % len(SEED_COLORS)]]
    episodes = run["episode"].to_numpy(dtype=np.int64)
    ret = run["return"].to_numpy(dtype=np.float64)
    leaves = {"return": ret, "length": run["length"], "epsilon": run["epsilon"]}
    if window:
        # the authors' (leading) window: the point at episode e averages e ... e + window - 1
        leaves["return_ma"] = measures.moving_average(ret, window)
    for leaf, values in leaves.items():
        values = np.asarray(values, dtype=np.float64)
        rec.log(f"{base}/{leaf}", rr.SeriesLines(names=[f"seed {seed}"], colors=color), static=True)
        rec.send_columns(
            f"{base}/{leaf}",
            indexes=[rr.TimeColumn("episode", sequence=episodes[: len(values)])],
            columns=rr.Scalars.columns(scalars=values),
        )
