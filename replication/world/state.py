"""One environment's state as the loops see it: a :data:`~replication.world.loops.WORLD`
record of named fields and the physics arrays, built once from the scenario.

:class:`WorldState` is the one object the environment hands to every loop
(:mod:`replication.world.loops`): the learners' episodes, its own :meth:`advance`,
dm_control's path (:meth:`replication.world.physics.Physics.step`) and the physics
recording of :mod:`replication.speed`. Nothing outside reads the environment's private
attributes: what a loop needs is a field here.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from replication.world import loops, model
from replication.world.gazebo import CHUNK, GazeboWorld
from replication.world.scenarios import Scenario

#: What an episode start records for a replay: everything the next step depends on (the
#: solver's warm start too), so that a replay is the recorded physics bit for bit.
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class WorldState:
    """The :data:`~replication.world.loops.WORLD` record (``record``, one element; its
    fields by name: ``state.world.iteration``) and the physics arrays
    (``physics = (qpos, qvel, ctrl, draws, trace)``) of one environment.

    Args:
        scenario: the scenario (every field an iteration depends on is copied in).
        data, mj_model: the MuJoCo data and model the loops step (``Physics.data``,
            ``Physics.model``).
    """

    def __init__(self, scenario: Scenario, data, mj_model):
        self.scenario = scenario
        self.data = data
        self.mj_model, self.mj_data = mj_model.ptr, data.ptr  # the raw MuJoCo structs
        self.record = loops.record_array(loops.WORLD)
        w = self.world = loops.fields(self.record)
        m = mj_model.ptr
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "root")
        w.m, w.d = m._address, data.ptr._address
        w.quat = int(m.jnt_qposadr[root]) + 3
        w.rate_index = int(m.jnt_dofadr[root]) + 4  # the free joint's angular velocity about y
        w.quat_y = scenario.pitch_reading == "quat_y"
        w.limit, w.cap = scenario.pitch_limit, scenario.max_iterations
        w.radius, w.dt = model.WHEEL_RADIUS, float(m.opt.timestep)
        w.nstep = scenario.control_period
        w.previous = math.nan
        self.draws = np.zeros((2, CHUNK), dtype=np.int64)  # the Gazebo world's drawn steps
        self.trace = np.zeros(0)
        self.gazebo = GazeboWorld(scenario, self) if scenario.stepwise else None
        if self.gazebo is None:
            w.hold_period = scenario.command_hold
        self.starts: list[tuple[np.ndarray, int]] = []  # recorded: (start state, offset)
        self.ends: list[np.ndarray] = []  # recorded: each episode's final qpos
        self._recording = False
        self._bind()

    def _bind(self) -> None:
        d = self.data
        self.physics = (d.qpos, d.qvel, d.ctrl, self.draws, self.trace)
        # views of the fields the Python side checks before every iteration
        r = self.record
        self._wk, self._wn, self._gk, self._gn = r["wk"], r["wn"], r["gk"], r["gn"]

    # --- episodes -----------------------------------------------------------------------
    def before_reset(self) -> None:
        """Called before mjData is reset (the Gazebo world keeps what a reset keeps)."""
        if self._recording:
            self.world.trace_on = 0  # a reset's own steps (a wait) are not the episode's
            if len(self.ends) < len(self.starts):
                self.ends.append(self.data.qpos.copy())
        if self.gazebo is not None:
            self.gazebo.before_reset()

    def after_data_reset(self) -> None:
        """Called right after ``mj_resetData``: the episode's clocks start at 0."""
        w = self.world
        w.iteration = 0
        w.time = self.data.time
        w.next_hold = 0.0

    def after_reset(self, random: np.random.RandomState) -> None:
        """Called once the robot is placed: the Gazebo world's reset and wait; then, while
        recording, the episode's start state."""
        if self.gazebo is not None:
            self.gazebo.after_reset(random)
        if self._recording and self.world.trace_n < len(self.trace):
            state = np.empty(mujoco.mj_stateSize(self.mj_model, STATE_SPEC))
            mujoco.mj_getState(self.mj_model, self.mj_data, state, STATE_SPEC)
            self.starts.append((state, int(self.world.trace_n)))
            self.world.trace_on = 1

    def forget(self) -> None:
        """A new simulation session: nothing carries over from earlier episodes."""
        if self.gazebo is not None:
            self.gazebo.forget()

    # --- iterations ----------------------------------------------------------------------
    def ensure_draws(self, network: bool = False) -> None:
        """Draws the world's next chunk of iteration lengths where it is used up (with
        ``network``, also that of the iterations whose action a network computes)."""
        g = self.gazebo
        if g is None:
            return
        if g.drawn and self._wk[0] == self._wn[0]:
            g.refill(0)
        if network and g.network_drawn and self._gk[0] == self._gn[0]:
            g.refill(1)

    def advance(
        self, v: float, network: bool = False, training: bool = False
    ) -> tuple[float, bool, bool]:
        """One iteration at command ``v`` m/s: (reading, left the limit, reached the cap);
        ``network``: a network computed it, ``training``: an iteration of a learner's
        training loop (:func:`replication.world.loops.iterate`). Physics is left running
        (only the end of a learner's episode pauses it: :meth:`end_episode`)."""
        self.ensure_draws(network)
        self.world.paused = 0
        return loops.advance(self.record, self.physics, v, network, training)

    def iteration_steps(self) -> None:
        """One iteration's physics (the command was given with :meth:`command`)."""
        self.ensure_draws()
        self.world.paused = 0
        loops.iteration_steps(self.record, self.physics, False)

    def end_episode(self) -> None:
        """A learner's episode ended as the authors' loop ends one: physics paused (the
        next reset is a paused one: :mod:`replication.world.gazebo`)."""
        self.world.paused = 1

    def command(self, v: float) -> None:
        """The wheel command ``v`` m/s, as the plugin takes it."""
        loops.command(self.record, self.data.ctrl, v)

    def reading(self) -> float:
        """The pitch reading the loop gets now (a stale message right after a paused
        reset in the Gazebo world)."""
        return loops.reading(self.record, self.data.qpos)

    def fresh_reading(self) -> float:
        """The pitch now, in the scenario's reading."""
        return loops.fresh_reading(self.record, self.data.qpos)

    # --- recording the physics, for a bare replay (replication.speed) ---------------------
    def record_physics(self, steps: int) -> None:
        """Records the physics of the coming episodes, up to ``steps`` physics steps: each
        episode's start state (after its reset), the servo target of each of its steps,
        and its final ``qpos`` (:meth:`recorded`)."""
        self.trace = np.zeros(int(steps))
        self.starts, self.ends = [], []
        self._recording = True
        self.world.trace_on, self.world.trace_n = 0, 0
        self._bind()

    def physics_with(self, trace: np.ndarray) -> tuple:
        """:attr:`physics` with another trace (a recording to replay)."""
        return (*self.physics[:4], np.ascontiguousarray(trace, dtype=np.float64))

    def recorded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
        """The episodes recorded whole, the one running now included unless the trace
        filled during it: (start states, offsets of each episode's steps into the trace
        and the end, the trace, each episode's final ``qpos``)."""
        n = int(self.world.trace_n)
        ends = list(self.ends)
        if len(ends) < len(self.starts):
            ends.append(self.data.qpos.copy())  # the episode running now ends here
        whole = len(ends)
        if whole and n == len(self.trace):
            whole -= 1  # the trace filled during the last episode
        starts = self.starts[:whole]
        end = self.starts[whole][1] if whole < len(self.starts) else n
        offsets = np.array([o for _, o in starts] + [end], dtype=np.int64)
        states = np.array([s for s, _ in starts]).reshape(whole, -1)
        return states, offsets, self.trace[:end].copy(), ends[:whole]
