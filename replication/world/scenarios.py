"""Scenarios: every choice the paper leaves open, or that paper and code answer differently.

A :class:`Scenario` is a frozen record of those choices. The registry holds

* ``paper`` -- the paper's text and the URDF as written;
* ``gazebo`` -- the world the authors' experiments really ran in, rebuilt from their
  code: the URDF's second drive plugin zeroes every velocity before every physics step,
  the diff-drive plugin's 10 Hz clock and its reset, the random length of an iteration of
  their ROS loop, and the paused reset that makes the first reading stale;
* ``original-code`` -- an ablation: the authors' reading (quaternion-y pitch and its
  limit) in a free-dynamics world with 1 ms iterations and no command hold. It was first
  built as "what the authors' code did" from the random-policy episode lengths alone;
  the authors' pre-fill trace shows the hold was active, so it is not their world;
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
from typing import Any

from replication.validation import (
    CONTROL_PERIOD,
    POSITIVE,
    Boolean,
    Choice,
    Histogram,
    Number,
    OrNone,
    ScenarioError,
    check_fields,
    check_names,
    fail,
    unknown,
)
from replication.world import model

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
    """Wheel torque limit, N m. Default: the URDF's ``<torque>10</torque>``, which the ROS 1
    diff-drive plugin does not read (it reads ``wheelTorque``, default 5:
    :data:`PLUGIN_DEFAULT_TORQUE`, the ``gazebo`` scenario's value)."""
    com_x: float = model.CHASSIS_COM_X_URDF
    """Chassis centre of mass along x from the box centre, m (URDF +0.0375, the
    box's front face; over the axle is :data:`replication.world.model.COM_OVER_AXLE_X`)."""
    servo_gain: float = model.DEFAULT_SERVO_GAIN
    """Wheel velocity-servo gain kv, N m per rad/s (not in the URDF; chosen by
    measurement, see :mod:`replication.world.model`)."""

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

    # --- the authors' Gazebo world (see replication.world.gazebo) ----------------------------
    velocity_reset: bool = False
    """Zero every velocity (all of ``qvel``) before every physics step. The URDF the
    launch files spawn (``urdf/robot3.urdf.xacro``, the ``libgazebo_ros_planar_move.so``
    block) loads ``gazebo_ros_planar_move`` on ``cmd_vel2``, which nothing publishes; its
    ``UpdateChild`` runs on ``ConnectWorldUpdateBegin`` (before every physics step) and
    calls ``SetLinearVel``/``SetAngularVel`` with the zero command, which Gazebo classic's
    ``Model`` applies to every link (``gazebo_plugins/src/gazebo_ros_planar_move.cpp``,
    kinetic/melodic). The robot cannot build momentum: each step starts from rest."""
    steps_per_iteration: tuple[float, ...] = ()
    """Shares of iterations lasting 0, 1, 2, ... physics steps, drawn per iteration from
    the task's ``random``; empty: every iteration is ``control_period`` steps. The authors'
    loop let physics run between its ``unpause`` and ``pause`` service calls
    (``SelfBalanceDeepRLQ.ipynb`` cells 22 and 28), so an iteration lasted a random
    number of steps; :data:`GAZEBO_STEP_COUNTS` are counted from their pre-fill trace
    (:func:`replication.evidence.prefill_fingerprints`)."""
    targets_survive_reset: bool = False
    """The diff-drive plugin's reset, as ``gazebo_ros_diff_drive.cpp`` (ROS 1,
    kinetic-devel) does it: ``Reset()`` sets ``last_update_time_`` to the reset time and
    clears the stored command (``x_ = 0``) but leaves the wheel joints' velocity targets
    (``SetParam("vel")``), so the previous episode's last targets act until the first
    ``UpdateChild`` with ``t - last_update_time_ > update_period_`` -- the step starting at
    ``command_hold + 1 step`` -- which applies the newest command. Updates are checked at
    the start of every physics step. Gazebo classic's world reset leaves the ODE motors'
    target velocity and maximum force as they were (``World::Reset`` -> ``ODEJoint::Reset``:
    ``dJointReset`` clears only the solver's lambdas; Gazebo 7.8.1 and 9.12.0, cited in
    ``docs/sources.md``). False: the first command of an episode acts at once and the hold
    clock restarts at 0 (the ablation "targets reset" measures what that would change)."""
    network_steps_per_iteration: tuple[float, ...] = ()
    """Shares of iterations lasting 0, 1, 2, ... physics steps among the iterations whose
    action the network computed (the DQN's greedy actions); empty: as every other
    iteration (``steps_per_iteration``). In the authors' training loop the network's
    ``model.predict`` runs while physics runs: the loop's last call of an iteration is
    ``unpause`` and the next iteration predicts before it publishes and reads
    (``SelfBalanceDeepRLQ.ipynb`` cell 28), so such an iteration lasts longer by the
    prediction's latency, which the authors' output does not record."""
    publish_after_steps: bool = False
    """The learners' training loop publishes an iteration's command after its physics
    steps, right before its reading: the authors' training loop (cell 28: ``unpause``,
    ``publish``, read, ``pause``, and ``unpause`` again at the end of the iteration) lets
    the steps between two readings run under the previous command. Their pre-fill loop
    (cell 22: ``publish``, ``pause``, read, ``unpause``) publishes first, as every other
    loop here does (the pre-fill, rollouts, dm_env steps). False: the training loop
    publishes first too."""
    stale_first_reading: float | None = None
    """None: the first reading of an episode is the reset state. A number p: a reset after
    a learner's episode happens with physics paused, as in the authors' loop (cell 28
    calls ``pause`` before its limit check and ``break`` s before the next ``unpause``),
    so the reset, the 1 s wait and the first reading saw no physics step and no new IMU
    message: the episode's first reading is the previous episode's last, and the first
    iteration's reading, taken right after ``unpause`` and ``publish`` with no wait, is
    still that stale message with probability p (:data:`GAZEBO_STALE_AFTER_FAILURE`,
    from the log). A reset with physics running (the first of a session, the one after
    the pre-fill) reads afresh."""
    reset_wait: float = 0.0
    """Seconds of physics run between a running reset and its first reading, the previous
    targets acting until the plugin's first update (the notebook's ``time.sleep(1)``
    after ``reset_simulation``, cells 22 and 28; physics runs during it only when the
    previous segment ended unpaused: before the pre-fill and the first training episode)."""

    description: str = field(default="", compare=False)
    """One line on what this scenario is for."""

    def __post_init__(self) -> None:
        for name in ("steps_per_iteration", "network_steps_per_iteration"):
            if isinstance(getattr(self, name), list):  # from JSON
                object.__setattr__(self, name, tuple(getattr(self, name)))
        check_fields(self, _BOUNDS, ScenarioError)
        if self.stepwise:
            steps = self.command_hold / self.physics_dt
            if abs(steps - round(steps)) > 1e-6:
                fail(
                    ScenarioError,
                    "command_hold",
                    self.command_hold,
                    f"a whole number of physics steps ({self.physics_dt:g} s) in a "
                    "scenario stepped one physics step at a time",
                )

    @property
    def stepwise(self) -> bool:
        """True if an iteration must be simulated one physics step at a time
        (:mod:`replication.world.gazebo`): any of the Gazebo-world fields is set."""
        return (
            self.velocity_reset
            or bool(self.steps_per_iteration)
            or bool(self.network_steps_per_iteration)
            or self.publish_after_steps
            or self.targets_survive_reset
            or self.stale_first_reading is not None
            or self.reset_wait > 0.0
        )

    @property
    def iteration_seconds(self) -> float:
        """Simulated seconds per agent iteration, on average: ``control_period`` physics
        steps, or in a world that draws them, the mean of ``steps_per_iteration``."""
        if self.steps_per_iteration:
            mean = sum(k * p for k, p in enumerate(self.steps_per_iteration))
            return mean * self.physics_dt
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
    "control_period": CONTROL_PERIOD,
    "max_iterations": POSITIVE,
    "command_hold": Number(0.0, 10.0),
    "physics_dt": Number(0.0, 0.05, lo_open=True),
    "torque_limit": Number(0.0, 1e3, lo_open=True),
    "com_x": Number(-0.2, 0.2),
    "servo_gain": Number(0.0, 1e3, lo_open=True),
    "pitch_reading": Choice(PITCH_READINGS),
    "pitch_limit": Number(0.0, 90.0, lo_open=True),
    "init_tilt": Number(0.0, 45.0),
    "velocity_reset": Boolean(),
    "steps_per_iteration": Histogram(max_len=16),
    "targets_survive_reset": Boolean(),
    "network_steps_per_iteration": Histogram(max_len=64),
    "publish_after_steps": Boolean(),
    "stale_first_reading": OrNone(Number(0.0, 1.0)),
    "reset_wait": Number(0.0, 10.0),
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
    description="An ablation: the authors' quaternion-y reading and limit in a free-dynamics "
    "world with 1 ms iterations and no command hold (not their world: their pre-fill trace "
    "shows the hold).",
)

#: Iterations of 0, 1, 2, 3, 4, 5 physics steps in the authors' pre-fill trace (900
#: transitions after the first 100), as :func:`replication.evidence.prefill_fingerprints`
#: counts them; ``tests/test_gazebo.py`` recounts them from the committed trace.
GAZEBO_STEP_COUNTS: tuple[int, ...] = (11, 315, 510, 57, 5, 2)
#: (failed episodes followed by a zero-reward episode, failed episodes followed by any)
#: in the authors' log (:func:`replication.evidence.stale_after_failure` recounts them).
GAZEBO_STALE_AFTER_FAILURE: tuple[int, int] = (26, 31)
#: The ROS 1 diff-drive plugin's torque: it reads ``wheelTorque`` (default 5.0,
#: ``gazebo_ros_diff_drive.cpp`` kinetic-devel ``Load()``: ``getParameter<double>(
#: wheel_torque, "wheelTorque", 5.0)``) and sets each wheel joint's ``fmax`` to it; the
#: URDF's ``<torque>10</torque>`` is a name this plugin does not read.
PLUGIN_DEFAULT_TORQUE = 5.0
#: The notebook's ``time.sleep(1)`` after each ``/gazebo/reset_simulation`` (cells 22, 28), s.
NOTEBOOK_RESET_WAIT = 1.0
#: Servo gain of the velocity actuator in the velocity-reset world: with every step
#: starting from rest, ``kv dt / I_wheel = 146`` takes an unclipped joint to 99.3 % of
#: its target within the step, as ODE's joint motor does; clipped, it applies the torque
#: limit, as ODE applies ``fmax``. (Without the reset, gains above the explicit bound
#: chatter: :mod:`replication.world.model`.)
GAZEBO_SERVO_GAIN = 10.0

GAZEBO = Scenario(
    name="gazebo",
    pitch_reading="quat_y",
    pitch_limit=CODE_PITCH_LIMIT,
    torque_limit=PLUGIN_DEFAULT_TORQUE,
    servo_gain=GAZEBO_SERVO_GAIN,
    init_tilt=0.0,
    velocity_reset=True,
    steps_per_iteration=tuple(c / sum(GAZEBO_STEP_COUNTS) for c in GAZEBO_STEP_COUNTS),
    targets_survive_reset=True,
    publish_after_steps=True,
    stale_first_reading=GAZEBO_STALE_AFTER_FAILURE[0] / GAZEBO_STALE_AFTER_FAILURE[1],
    reset_wait=NOTEBOOK_RESET_WAIT,
    description="The authors' world, rebuilt from their code: velocities zeroed before every "
    "physics step, 5 N m wheels, the plugin's 10 Hz clock and reset, random iteration "
    "lengths, the training loop's order (publish, then read), paused resets with stale "
    "first readings; their quaternion-y reading.",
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

REGISTRY: dict[str, Scenario] = {
    s.name: s for s in (PAPER, GAZEBO, ORIGINAL_CODE, LEARNABLE, UPRIGHT_COM)
}


def deviations(scenario: Scenario, reference: Scenario) -> tuple[str, ...]:
    """The fields (in :data:`FIELDS` order) in which ``scenario`` differs from ``reference``."""
    return tuple(f for f in FIELDS if getattr(scenario, f) != getattr(reference, f))


#: The fields in which ``learnable`` differs from ``paper`` (the ablation of notebook 05
#: sets each back in turn; the report states, from those runs, what each one does).
LEARNABLE_DEVIATIONS: tuple[str, ...] = deviations(LEARNABLE, PAPER)

#: The mechanisms of ``gazebo``, each with the fields that turn it off -- the value a world
#: without it has -- undone in turn in its ablation (notebook 05). The velocity reset takes
#: the servo gain with it: the high gain is only stable when every step starts from rest.
GAZEBO_MECHANISMS: dict[str, dict[str, Any]] = {
    "no velocity reset": {"velocity_reset": False, "servo_gain": model.DEFAULT_SERVO_GAIN},
    "10 N m": {"torque_limit": model.WHEEL_TORQUE_LIMIT},  # the URDF's <torque>10</torque>
    "no command hold": {"command_hold": 0.0},
    "targets reset": {"targets_survive_reset": False},
    "command before the steps": {"publish_after_steps": False},
    "1 step per iteration": {"steps_per_iteration": ()},
    "fresh first reading": {"stale_first_reading": None},
    "true pitch, 5 deg": {"pitch_reading": "true", "pitch_limit": 5.0},
    "1 deg initial tilt": {"init_tilt": PAPER.init_tilt},
}
#: Per ablated scenario: mechanism label -> the overrides that undo it (``learnable``: each
#: of its deviations from ``paper`` set back).
ABLATIONS: dict[str, dict[str, dict[str, Any]]] = {
    "gazebo": GAZEBO_MECHANISMS,
    "learnable": {f"{f} as paper": {f: getattr(PAPER, f)} for f in LEARNABLE_DEVIATIONS},
}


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
