"""The paper's diagrams: Fig. 1 (:func:`model_block_diagram`), Fig. 3
(:func:`controller_block_diagram`) drawn with matplotlib patches, and Fig. 5
(:func:`dqn_architecture`), each network neuron by neuron from its layer widths. Numbers
(masses, sizes, limits, the iteration's length) are read from the scenario drawn, which
every title names. Degrees carry their sign (:func:`pitch_limit_text`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import Ellipse, FancyArrowPatch, FancyBboxPatch

from replication import env as env_mod
from replication.env import PAPER_ACTIONS
from replication.outputs.figures import style
from replication.world import model, scenarios


def _box(ax, xy, text, w=0.22, h=0.12, colour=style.PLANT_COLOUR, fontsize=8.0):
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


def iteration_text(sc: scenarios.Scenario) -> str:
    """How long one agent iteration lasts in ``sc``: ``1 ms (one physics step)``,
    ``2 physics steps of 1 ms (2 ms)``, or, for iterations of a drawn number of steps
    (``steps_per_iteration``), ``0–3 steps of 1 ms, drawn (mean 1.71)``."""
    dt = f"{sc.physics_dt * 1000:g} ms"
    shares = np.asarray(sc.steps_per_iteration, dtype=float)
    if len(shares):
        counts = np.flatnonzero(shares > 0)
        mean = float(np.dot(np.arange(len(shares)), shares) / shares.sum())
        return f"{counts[0]}–{counts[-1]} steps of {dt}, drawn (mean {mean:.2f})"
    if sc.control_period == 1:
        return f"{dt} (one physics step)"
    return f"{sc.control_period} physics steps of {dt} ({sc.iteration_seconds * 1000:g} ms)"


def _two_lines(text: str) -> str:
    """``text`` broken once, after its comma or before its parenthesis."""
    if ", " in text:
        return text.replace(", ", ",\n", 1)
    return text.replace(" (", "\n(", 1)


def _blocks(labels: Mapping[str, str], sc: scenarios.Scenario) -> pd.DataFrame:
    """A diagram's blocks and their labels, with the scenario drawn."""
    return pd.DataFrame(
        {
            "scenario": sc.name,
            "block": list(labels),
            "label": [v.replace("\n", " ") for v in labels.values()],
        }
    )


def model_block_diagram(scenario=None) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 1, "Simple Block Diagram of the Model": chassis, wheels, drive, IMU, controller.

    Numbers (masses, sizes, limits) are read from :mod:`replication.world.model` and the
    scenario, so the diagram shows the model that is simulated.

    Returns:
        ``(figure, blocks)``: the blocks and their labels as a table.
    """
    sc = scenarios.get(scenario or "paper")
    style.setup()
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
    colours = {"controller": style.CONTROLLER_COLOUR, "imu": style.SENSOR_COLOUR}
    boxes = {
        k: _box(
            ax,
            pos[k],
            labels[k],
            w=widths.get(k, 0.22),
            h=0.27,
            colour=colours.get(k, style.PLANT_COLOUR),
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
    fig.suptitle(style.title("Fig. 1", "Simple Block Diagram of the Model", sc.name), y=0.98)
    return fig, _blocks(labels, sc)


def controller_block_diagram(scenario=None) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 3, "Controller Block Diagram": the feedback loop the controllers close.

    Returns:
        ``(figure, blocks)``.
    """
    sc = scenarios.get(scenario or "paper")
    style.setup()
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
        "plant": "Robot (MuJoCo)\none iteration:\n" + _two_lines(iteration_text(sc)),
        "sensor": f"IMU\npitch reading: {sc.pitch_reading}",
    }
    boxes = {
        "controller": _box(
            ax, (0.42, sy), labels["controller"], w=0.22, h=0.26, colour=style.CONTROLLER_COLOUR
        ),
        "plant": _box(ax, (0.74, sy), labels["plant"], w=0.25, h=0.3),
        "sensor": _box(
            ax, (0.58, 0.16), labels["sensor"], w=0.22, h=0.24, colour=style.SENSOR_COLOUR
        ),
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
    fig.suptitle(style.title("Fig. 3", "Controller Block Diagram", sc.name), y=0.99)
    return fig, _blocks(labels, sc)


def network_layers(shapes: Sequence[tuple[int, int]]) -> pd.DataFrame:
    """A Q network's layers from its linear layers' ``(out, in)`` shapes
    (:func:`replication.agents.layer_shapes`).

    Returns:
        One row per layer: ``layer``, ``width``, ``activation``, ``parameters``.
    """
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


def _draw_network(ax: plt.Axes, layers: pd.DataFrame, actions: Sequence[float]) -> None:
    """One network, neuron by neuron: the widest layer fills the height; a narrow one
    (the outputs, each labelled with its action) is spread to at least
    :data:`NODES_MIN_STEP` between neurons."""
    widths = layers["width"].tolist()
    xs = np.linspace(0.08, 0.92, len(widths))
    biggest = max(widths)
    step = max(2 * NODES_HALF_HEIGHT / max(biggest - 1, 1), NODES_MIN_STEP)
    coords = []
    for x, n in zip(xs, widths, strict=True):
        half = min(NODES_HALF_HEIGHT, step * (n - 1) / 2)
        coords.append((x, np.linspace(NODES_CENTRE - half, NODES_CENTRE + half, n)))
    for (x0, y0), (x1, y1) in zip(coords[:-1], coords[1:], strict=True):
        for a in y0:
            ax.plot([x0, x1], np.c_[np.full_like(y1, a), y1].T, color="0.6", lw=0.25, alpha=0.5)
    radius = min(0.012, 0.35 / biggest)
    last = len(coords) - 1
    for k, ((x, ys), row) in enumerate(zip(coords, layers.itertuples(), strict=True)):
        colour = style.CONTROLLER_COLOUR if k == 0 else style.PLANT_COLOUR
        colour = style.SENSOR_COLOUR if k == last else colour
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


def dqn_architecture(
    networks: Mapping[str, Sequence[tuple[int, int]]],
    scenario: str,
    actions: Sequence[float] | None = None,
) -> tuple[plt.Figure, pd.DataFrame]:
    """Fig. 5: each network drawn neuron by neuron from its actual layer widths.

    Args:
        networks: panel title -> the network's ``(out, in)`` layer shapes
            (:func:`replication.agents.layer_shapes`; this module imports no torch).
        scenario: the scenario the networks are trained in (named in the title).
        actions: output labels (default: the paper's 10 velocities).

    Returns:
        ``(figure, layers)`` with ``scenario`` and ``network`` columns.
    """
    actions = PAPER_ACTIONS if actions is None else actions
    style.setup()
    fig, axes = plt.subplots(1, len(networks), figsize=(4.6 * len(networks), 4.4), squeeze=False)
    tables = []
    for ax, (name, shapes) in zip(axes[0], networks.items(), strict=True):
        layers = network_layers(shapes)
        _draw_network(ax, layers, actions)
        ax.set_title(f"{name}\n{int(layers['parameters'].sum())} parameters", fontsize=9)
        layers.insert(0, "network", name)
        layers.insert(0, "scenario", scenario)
        tables.append(layers)
    fig.suptitle(
        style.title("Fig. 5", "Sample Deep Q Network Architecture", f"trained in {scenario}")
    )
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig, pd.concat(tables, ignore_index=True)
