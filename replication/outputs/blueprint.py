"""The viewer's layout of a recording (``rerun.blueprint``), saved beside it as ``<name>.rbl``.

A recording holds rollouts or learning curves, never both: a time-series view plots
against the time panel's one timeline, rollouts play on ``sim_time`` and learning curves
lie on ``episode``, so a tab of either kind beside the other would stay empty.

* **Rollouts** (:func:`rollouts`): a tab per policy (a tab per group, then a tab per policy,
  for two-level names; a tab per base scenario between them when a group has more than
  :data:`TAB_MAX`), named as a reader says it, with its scenario ("PID · gazebo"). In
  it a large 3D view of that policy's robot, its floor and its limit lines, the eye
  following the robot; the camera frames beside it when logged; and time series of pitch
  with its limit lines and a marker at each episode's start, command and base speed, the
  wheel speeds, and the Q values (a taller plot, so that its ten-line legend fits).
* **Learning curves** (:func:`learning_curves`): a view per configuration, each seed's
  return (or its moving average) one line; more than :data:`GRID_MAX` configurations go in
  a tab per section (per learner), each a grid; past :data:`SECTION_MAX` views a section
  has a tab per page, each page a grid of whole scenarios of at most that many views (a
  seed legend fits a view of a 2 × 3 grid, not of a 5 × 3 one).

Every view lists the entity paths it shows. A query such as ``$origin/**/return_ma``
matches nothing in Rerun 0.41 (``/**`` is allowed only at the end of a path).
:func:`read` loads a saved ``.rbl`` back as a tree of :class:`Node`, and :func:`shown`
resolves a view's query the way the viewer does, so tests can check what each view shows.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from replication import files
from replication.outputs import scene

#: The timeline a recording of rollouts opens on, and a recording of learning curves.
ROLLOUT_TIMELINE = "sim_time"
CURVE_TIMELINE = "episode"
#: At most this many learning-curve views share one grid; more go in tabs per section.
GRID_MAX = 6
#: At most this many learning-curve views in one section's grid; more: pages of scenarios.
SECTION_MAX = 6
#: At most this many policies' tabs in one bar (about what a 1600 px window shows); a
#: group with more gets a tab per base (:func:`_split_by_base`).
TAB_MAX = 8
#: Row shares of the rollout plots: pitch, command and base speed, wheel speeds, Q values.
PLOT_SHARES = (1, 1, 1, 2)
_KINDS = {1: "tabs", 2: "horizontal", 3: "vertical", 4: "grid"}


@dataclass
class PolicyPanel:
    """What a policy's tab shows."""

    entity: str  #: the policy's entity path, e.g. ``PID`` or ``learner_A/gazebo``
    label: str  #: the tab's name, e.g. ``PID · gazebo``
    limit: float  #: the true-pitch limit, degrees
    group: str = ""  #: the group tab's name for two-level names ("" for none)
    q_values: bool = False  #: Q values were logged
    camera: bool = False  #: camera frames were logged
    start: tuple[float, float, float] = (0.0, 0.0, 0.1)  #: first chassis position, m


@dataclass
class CurvePanel:
    """One learning-curve view: a configuration, a line per seed."""

    label: str  #: the view's name, e.g. ``Q-learning α 0.7 · gazebo``
    section: str  #: the tab it goes in when there are many views, e.g. ``Q-learning``
    series: list[str] = field(default_factory=list)  #: the entity path of each seed's line
    moving_average: bool = True  #: the lines are moving averages


def _series(name: str, origin: str, leaves: Sequence[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin=origin,
        contents=[f"+ {origin}/{leaf}" for leaf in leaves],
        name=name,
        plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop),
    )


def _policy_layout(p: PolicyPanel) -> rrb.Container:
    start = np.asarray(p.start, dtype=np.float64)
    ent = f"/{p.entity}"
    robot = rrb.Spatial3DView(
        origin="/",
        contents=[f"+ {ent}/robot/**", f"+ {ent}/limits/**", f"+ {ent}/floor"],
        name=f"robot, red lines at ±{p.limit:.3g}° (the eye follows the robot)",
        eye_controls=rrb.EyeControls3D(
            position=start + np.asarray(scene.EYE_OFFSET),
            look_target=start,
            eye_up=[0.0, 0.0, 1.0],
            tracking_entity=f"{ent}/limits/view",
        ),
        line_grid=rrb.LineGrid3D(
            visible=True, spacing=0.1, color=[110, 110, 110, 255], stroke_width=1.0
        ),
    )
    left: rrb.Container | rrb.View = robot
    if p.camera:
        camera = rrb.Spatial2DView(origin=f"{ent}/camera", name="MuJoCo camera")
        left = rrb.Vertical(robot, camera, row_shares=[3, 1])
    plots = [
        _series(
            f"pitch (deg), ±{p.limit:.3g}° limit, ▼ episode start",
            ent,
            ("pitch_deg", "pitch_limit_deg", "episode_start"),
        ),
        _series("command and base speed (m/s)", ent, ("command_m_s", "base_speed")),
        _series("wheel speeds (rad/s)", ent, ("wheel_speed",)),
    ]
    if p.q_values:
        plots.append(_series("Q value per action", ent, ("q_values",)))
    column = rrb.Vertical(*plots, row_shares=list(PLOT_SHARES[: len(plots)]))
    return rrb.Horizontal(left, column, column_shares=[3, 2], name=p.label)


def _blueprint(root: rrb.Container, timeline: str) -> rrb.Blueprint:
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline),
        auto_layout=False,
        auto_views=False,
    )


def _split_by_base(members: list[PolicyPanel]) -> list[rrb.Container]:
    """More than :data:`TAB_MAX` tabs: one tab per base (a label's text before its first
    comma, e.g. ``gazebo`` of ``gazebo, no velocity reset``), each holding its variants."""
    bases: dict[str, list[PolicyPanel]] = {}
    for p in members:
        bases.setdefault(p.label.split(", ", 1)[0], []).append(p)
    out: list[rrb.Container] = []
    for base, ps in bases.items():
        if len(ps) == 1:
            out.append(_policy_layout(ps[0]))
            continue
        short = [
            replace(p, label=p.label.split(", ", 1)[1] if ", " in p.label else p.label) for p in ps
        ]
        out.append(rrb.Tabs(*(_policy_layout(p) for p in short), name=base))
    return out


def rollouts(panels: Sequence[PolicyPanel]) -> rrb.Blueprint:
    """The layout of a recording of rollouts: a tab per policy, grouped by ``group``."""
    if not panels:
        return rrb.Blueprint(auto_layout=True, auto_views=True)
    tabs: list[rrb.Container] = []
    groups: dict[str, list[PolicyPanel]] = {}
    for p in panels:
        groups.setdefault(p.group, []).append(p)
    for head, members in groups.items():
        views = (
            _split_by_base(members)
            if len(members) > TAB_MAX
            else [_policy_layout(p) for p in members]
        )
        if head:
            tabs.append(rrb.Tabs(*views, name=head))
        else:
            tabs.extend(views)
    return _blueprint(rrb.Tabs(*tabs, active_tab=0), ROLLOUT_TIMELINE)


def _curve_view(c: CurvePanel) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(
        origin="/",
        contents=[f"+ /{s}" for s in c.series],
        name=c.label + (": return, moving average" if c.moving_average else ": return"),
        plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop),
    )


def _grid(views: list[rrb.TimeSeriesView], name: str) -> rrb.Grid:
    return rrb.Grid(*views, grid_columns=min(3, len(views)), name=name)


def _pages(subs: dict[str, list[CurvePanel]]) -> list[tuple[str, list[CurvePanel]]]:
    """Whole scenarios packed in order into pages of at most :data:`SECTION_MAX` views,
    each named by its scenario, or by its first and last ("paper … learnable")."""
    pages: list[tuple[list[str], list[CurvePanel]]] = []
    for sub, cs in subs.items():
        if pages and len(pages[-1][1]) + len(cs) <= SECTION_MAX:
            pages[-1][0].append(sub)
            pages[-1][1].extend(cs)
        else:
            pages.append(([sub], list(cs)))
    return [
        (names[0] if len(names) == 1 else f"{names[0]} … {names[-1]}", cs) for names, cs in pages
    ]


def _section(name: str, panels: list[CurvePanel]) -> rrb.Container:
    """A section's views in one grid, or, more than :data:`SECTION_MAX`, a tab per page of
    the scenarios (what follows the configuration in their names: scenario, variant)."""
    if len(panels) <= SECTION_MAX:
        return _grid([_curve_view(c) for c in panels], name)
    subs: dict[str, list[CurvePanel]] = {}
    for c in panels:
        subs.setdefault(c.label.partition(" · ")[2] or c.label, []).append(c)
    return rrb.Tabs(
        *(_grid([_curve_view(c) for c in cs], page) for page, cs in _pages(subs)), name=name
    )


def learning_curves(panels: Sequence[CurvePanel]) -> rrb.Blueprint:
    """The layout of a recording of learning curves: one grid, or a tab per section."""
    if not panels:
        return rrb.Blueprint(auto_layout=True, auto_views=True)
    if len(panels) <= GRID_MAX:
        root: rrb.Container = _grid([_curve_view(c) for c in panels], "learning curves")
    else:
        sections: dict[str, list[CurvePanel]] = {}
        for c in panels:
            sections.setdefault(c.section, []).append(c)
        root = rrb.Tabs(*(_section(name, cs) for name, cs in sections.items()), active_tab=0)
    return _blueprint(root, CURVE_TIMELINE)


def save(bp: rrb.Blueprint, application_id: str, path: str | Path) -> None:
    """Writes ``bp`` to ``path`` (an ``.rbl``) atomically."""
    with files.atomic_path(Path(path)) as tmp:
        bp.save(application_id, tmp)


# --- reading a saved blueprint back ---------------------------------------------------------
@dataclass
class Node:
    """A container or a view of a saved blueprint."""

    kind: str  #: ``tabs``, ``horizontal``, ``vertical``, ``grid``, or a view class (``TimeSeries``, ``3D``, ``2D``)
    name: str = ""  #: the display name
    children: list[Node] = field(default_factory=list)  #: a container's contents, in order
    shares: list[float] = field(default_factory=list)  #: column or row shares (linear containers)
    grid_columns: int | None = None  #: a grid's column count
    origin: str = "/"  #: a view's space origin
    query: list[str] = field(default_factory=list)  #: a view's query expressions

    @property
    def is_view(self) -> bool:
        return self.kind not in _KINDS.values()

    def views(self) -> list[Node]:
        """Every view under this node, depth first."""
        return [self] if self.is_view else [v for c in self.children for v in c.views()]


def read(path: str | Path) -> tuple[Node, str | None]:
    """A saved ``.rbl``: its root container as a :class:`Node` tree, and the time panel's timeline."""
    reader = RrdReader(str(path))
    fields: dict[str, dict[str, object]] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        got = fields.setdefault(chunk.entity_path.lstrip("/"), {})
        for name in batch.schema.names:
            if ":" in name:
                values = [v for v in batch.column(batch.schema.names.index(name)).to_pylist() if v]
                if values:
                    got[name.split(":", 1)[1]] = values[-1]

    def build(key: str) -> Node:
        f = fields.get(key, {})
        if key.startswith("container/"):
            kind = _KINDS[int(f["container_kind"][0])]
            return Node(
                kind=kind,
                name=(f.get("display_name") or [""])[0],
                children=[build(c) for c in f.get("contents", [])],
                shares=list(f.get("col_shares") or f.get("row_shares") or []),
                grid_columns=(f.get("grid_columns") or [None])[0],
            )
        return Node(
            kind=f["class_identifier"][0],
            name=(f.get("display_name") or [""])[0],
            origin=(f.get("space_origin") or ["/"])[0],
            query=list(fields.get(f"{key}/ViewContents", {}).get("query", [])),
        )

    root_id = bytes(fields["viewport"]["root_container"][0])
    root = build(f"container/{_uuid(root_id)}")
    timeline = (fields.get("time_panel", {}).get("timeline") or [None])[0]
    return root, timeline


def _uuid(raw: bytes) -> str:
    h = raw.hex()
    return f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:]}"


def shown(view: Node, entities: Iterable[str]) -> list[str]:
    """The entity paths among ``entities`` that ``view``'s query includes, as Rerun 0.41
    resolves it: ``+``/``-`` rules, ``$origin`` substituted, ``/**`` matching a subtree only
    at the end of a rule (anywhere else it is literal and matches no entity path)."""
    rules = []
    for expr in view.query:
        sign, _, rule = expr.strip().partition(" ")
        rule = rule.strip().replace("$origin", view.origin.rstrip("/"))
        rules.append((sign == "+", "/" + rule.strip("/") if rule != "/**" else "/**"))
    out = []
    for ent in entities:
        ent = "/" + ent.strip("/")
        included = False
        for plus, rule in rules:
            if rule == "/**":
                hit = True
            elif rule.endswith("/**"):
                base = rule[: -len("/**")]
                hit = ent == base or ent.startswith(base + "/")
            else:
                hit = ent == rule
            if hit:
                included = plus
        if included:
            out.append(ent)
    return out
