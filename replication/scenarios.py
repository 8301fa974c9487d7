"""Scenarios: every choice the paper leaves open, or that paper and code answer differently.

A :class:`Scenario` is a frozen record of those choices. The registry holds

* ``paper`` -- the paper's text and the URDF as written;
* ``original-code`` -- what the authors' code did (quaternion-y pitch, its limit, the
  iteration length their logs imply);
* ``learnable`` -- the smallest set of documented, measured deviations under which a
  controller and the paper's learners can balance (the fields in
  :data:`LEARNABLE_DEVIATIONS`);
* ``upright-com`` -- beyond the paper: ``learnable`` with the centre of mass over the
  axle, where upright is an equilibrium (the URDF's CoM sits 44 mm ahead of the axle,
  so "balancing" it within +-5 deg means accelerating forward at about 4 m/s^2).

Each field's docstring names its source. :func:`get` returns a registered scenario with
any field overridden by name; unknown names and out-of-range values raise
:class:`ScenarioError` naming the field and what is allowed, before any simulation.

No measured number is written here: the measurements behind each choice are made by
:mod:`replication.evidence` and the scenarios notebook (``notebooks/05_scenarios.py``)
and stated, from those data, in the report (``results/REPORT.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from replication import model
from replication.validation import (
    POSITIVE,
    Choice,
    Number,
    ScenarioError,
    check_fields,
    check_names,
    unknown,
)

#: Pitch readings: ``true`` is the chassis pitch in degrees (the paper's "pitch angle");
#: ``quat_y`` is what the authors' code fed its agents: ``imu.orientation.y * 180 / 3.14``,
#: i.e. ``sin(theta / 2) * 180 / 3.14``, about half the true pitch in degrees.
PITCH_READINGS = ("true", "quat_y")

#: The authors' "degrees" per unit of quaternion y, with their 3.14 (the DQN notebook's;
#: the controller nodes' 180/3.1416 is :data:`replication.controllers.CONTROLLER_SCALE`).
#: The one definition: :mod:`replication.env` reads the ``quat_y`` pitch with it.
QUAT_Y_SCALE = 180.0 / 3.14

#: The authors' code ends an episode when ``|q_y| * 180/3.14 >= 0.085 * 180/3.14``.
CODE_PITCH_LIMIT = 0.085 * QUAT_Y_SCALE


@dataclass(frozen=True)
class Scenario:
    """One complete, documented set of task choices. Defaults are the paper's."""

    name: str = "custom"
    """Registry name, or ``custom`` for an ad-hoc scenario."""

    # --- timing ------------------------------------------------------------------------
    control_period: int = 1
    """Physics steps per agent iteration. The paper does not state it (it was set by
    ROS service latency). Evidence: the lengths of random-policy episodes against the
    random early episodes of the authors' DQN log
    (:func:`replication.evidence.timing_table`, stated in the report)."""
    command_hold: float = 1.0 / model.PLUGIN_UPDATE_RATE
    """Seconds a wheel-speed command is held before the next one is read: the Gazebo
    diff-drive plugin updates its joint targets at ``updateRate`` = 10 Hz, i.e. 0.1 s.
    0 means every iteration's command takes effect at once."""
    physics_dt: float = model.PHYSICS_DT
    """MuJoCo time step, s (Gazebo ODE default 1 ms)."""

    # --- the robot ---------------------------------------------------------------------
    torque_limit: float = model.WHEEL_TORQUE_LIMIT
    """Wheel torque limit, N m (diff-drive plugin ``wheelTorque`` 10)."""
    com_x: float = model.CHASSIS_COM_X_URDF
    """Chassis centre of mass along x from the box centre, m (URDF +0.0375, the
    box's front face; over the axle is :data:`replication.model.COM_OVER_AXLE_X`)."""
    servo_gain: float = model.DEFAULT_SERVO_GAIN
    """Wheel velocity-servo gain kv, N m per rad/s (not in the URDF; chosen by
    measurement, see :mod:`replication.model`)."""

    # --- the task ----------------------------------------------------------------------
    pitch_reading: str = "true"
    """How pitch is read: ``true`` (paper) or ``quat_y`` (authors' code)."""
    pitch_limit: float = 5.0
    """Episode ends when ``|pitch reading| >= pitch_limit``, in the reading's units.
    Paper: 5 degrees; code: ``0.085 * 180/3.14`` = 4.873 quat-y "degrees" (9.75 deg true)."""
    init_tilt: float = 1.0
    """Initial pitch drawn uniformly from ``[-init_tilt, init_tilt]`` degrees (true
    pitch), at rest. The paper resets to upright and does not state a spread."""
    max_iterations: int = 2000
    """Iteration cap per episode (paper: 2000)."""

    description: str = field(default="", compare=False)
    """One line on what this scenario is for."""

    def __post_init__(self) -> None:
        check_fields(self, _BOUNDS, ScenarioError)

    @property
    def iteration_seconds(self) -> float:
        """Simulated seconds per agent iteration."""
        return self.control_period * self.physics_dt

    @property
    def model_params(self) -> model.ModelParams:
        """The physical parameters the MJCF is generated from."""
        return model.ModelParams(
            com_x=self.com_x,
            torque_limit=self.torque_limit,
            servo_gain=self.servo_gain,
            physics_dt=self.physics_dt,
        )

    def replace(self, **overrides) -> Scenario:
        """A copy with fields overridden by name (validated; the name records them,
        e.g. ``paper+control_period=2``)."""
        return with_overrides(self, **overrides)

    def to_dict(self) -> dict:
        """Plain-data form (JSON-safe)."""
        return dataclasses.asdict(self)


#: Every field's bound (see :mod:`replication.validation`): adding one is one line.
_BOUNDS = {
    "control_period": POSITIVE,
    "max_iterations": POSITIVE,
    "command_hold": Number(0.0, 10.0),
    "physics_dt": Number(0.0, 0.05, lo_open=True),
    "torque_limit": Number(0.0, 1e3, lo_open=True),
    "com_x": Number(-0.2, 0.2),
    "servo_gain": Number(0.0, 1e3, lo_open=True),
    "pitch_reading": Choice(PITCH_READINGS),
    "pitch_limit": Number(0.0, 90.0, lo_open=True),
    "init_tilt": Number(0.0, 45.0),
}


FIELDS = tuple(
    f.name for f in dataclasses.fields(Scenario) if f.name not in ("name", "description")
)


def with_overrides(base: Scenario, **overrides) -> Scenario:
    """Returns ``base`` with the named fields replaced, after checking every name."""
    check_names(overrides, FIELDS, ScenarioError, "scenario field(s)")
    if not overrides:
        return base
    changed = {k: v for k, v in overrides.items() if getattr(base, k) != v}
    name = (
        base.name
        if not changed
        else f"{base.name}+" + ",".join(f"{k}={v}" for k, v in sorted(changed.items()))
    )
    return dataclasses.replace(base, name=name, **overrides)


PAPER = Scenario(
    name="paper",
    description="The paper's text and the URDF as written: true pitch, +-5 deg, 10 Hz plugin hold.",
)

ORIGINAL_CODE = Scenario(
    name="original-code",
    pitch_reading="quat_y",
    pitch_limit=CODE_PITCH_LIMIT,
    command_hold=0.0,
    description="The authors' code: quaternion-y 'degrees', limit 0.085*180/3.14, and the "
    "timing their logs imply (1 ms iterations, commands effective at once).",
)

LEARNABLE = Scenario(
    name="learnable",
    command_hold=0.0,
    description="The smallest measured set of deviations from `paper` under which the "
    "paper's learners reach full-length episodes: only the command hold is removed.",
)

UPRIGHT_COM = Scenario(
    name="upright-com",
    command_hold=0.0,
    com_x=model.COM_OVER_AXLE_X,
    description="Beyond the paper: `learnable` with the chassis CoM over the axle, so that "
    "upright is an equilibrium and staying inside the limit means balancing, not sprinting.",
)

REGISTRY: dict[str, Scenario] = {s.name: s for s in (PAPER, ORIGINAL_CODE, LEARNABLE, UPRIGHT_COM)}


def deviations(scenario: Scenario, reference: Scenario) -> tuple[str, ...]:
    """The fields (in :data:`FIELDS` order) in which ``scenario`` differs from ``reference``."""
    return tuple(f for f in FIELDS if getattr(scenario, f) != getattr(reference, f))


#: The fields in which ``learnable`` differs from ``paper`` (the ablation of notebook 05
#: sets each back in turn; the report states, from those runs, what each one does).
LEARNABLE_DEVIATIONS: tuple[str, ...] = deviations(LEARNABLE, PAPER)


def names() -> tuple[str, ...]:
    """Registered scenario names."""
    return tuple(REGISTRY)


def get(name: str | Scenario = "paper", **overrides) -> Scenario:
    """The registered scenario ``name`` (or a Scenario) with fields overridden by name."""
    if isinstance(name, Scenario):
        base = name
    elif name in REGISTRY:
        base = REGISTRY[name]
    else:
        unknown(ScenarioError, "scenario", [name], REGISTRY)
    return with_overrides(base, **overrides)
