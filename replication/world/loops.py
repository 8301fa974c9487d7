"""The hot loops, written once: one iteration of the robot's world, the learners'
episodes, and the bare replay of recorded physics.

Every iteration the project simulates runs here, in every scenario: the environment's
own stepping (:meth:`replication.world.task.BalanceEnvironment.advance`, dm_control's
path, rollouts, the pre-fill, the Gymnasium adapter), tabular Q-learning's episodes and
the DQN's (with per-step updates too) and the physics floor's replay
(:mod:`replication.speed`). :mod:`replication.world.jit` compiles these functions with
numba (or leaves them Python, with the same numbers).

State lives in record arrays with named fields, one element each, that the Python side
owns and hands in: :data:`WORLD` (one environment: its physics pointers, the scenario's
fields, the Gazebo plugins' clocks; :class:`replication.world.task.BalanceEnvironment`
makes it), :data:`EPISODE` (one learner's episode: exploration, length, status) and
:data:`QTABLE` (Q-learning's rule and bins). The physics arrays travel together as
:data:`Physics`: ``(qpos, qvel, ctrl, draws, trace)``; ``draws`` holds the Gazebo world's
drawn iteration lengths, row 0 for every iteration, row 1 for iterations whose action the
network computed.

Random numbers stay in Python. An episode loop returns whenever the next iteration would
need a number not yet drawn -- the learner's chunk of uniforms and random actions, or the
world's chunk of iteration lengths -- and Python draws the next chunk from the same
generator at the same point as one draw at a time would, then calls again.
"""

from __future__ import annotations

import math

import numpy as np

from replication.world import jit
from replication.world.scenarios import QUAT_Y_SCALE

#: Degrees per radian.
RAD2DEG = 180.0 / math.pi
#: The paper's largest wheel command, m/s; commands are clipped to +-this.
MAX_COMMAND = 200.0
#: A command-hold update is due once simulated time is within this of it, s.
HOLD_TOLERANCE = 1e-9
#: An episode's status: running, left the pitch limit, reached the iteration cap.
RUNNING, LEFT, CAPPED = 0, 1, 2

WORLD = np.dtype(
    [
        # the physics and the task (set when the environment is made)
        ("m", np.uint64),  # mjModel address
        ("d", np.uint64),  # mjData address
        ("quat", np.int64),  # qpos index of the chassis quaternion's w
        ("rate_index", np.int64),  # qvel index of the chassis pitch rate
        ("quat_y", np.int64),  # 1: the authors' reading, 0: true pitch in degrees
        ("limit", np.float64),  # the episode ends when |reading| >= limit
        ("cap", np.int64),  # iterations per episode (max_iterations)
        ("radius", np.float64),  # wheel radius: servo target = command / radius
        ("dt", np.float64),  # physics step, s
        ("nstep", np.int64),  # physics steps per iteration unless drawn
        ("hold_period", np.float64),  # a command holds this long in simulated time, s
        ("stepwise", np.int64),  # 1: the authors' Gazebo world (replication.world.gazebo)
        ("velocity_reset", np.int64),  # zero every velocity before every physics step
        ("hold_steps", np.int64),  # Gazebo world: the diff-drive's update period, steps
        ("drawn", np.int64),  # Gazebo world: steps per iteration drawn (see draws)
        ("gdrawn", np.int64),  # Gazebo world: a network's iterations drawn apart (row 1)
        ("publish_after", np.int64),  # the command is published after the steps, then read
        ("stale_on", np.int64),  # Gazebo world: a paused reset, first readings stale
        # what changes
        ("time", np.float64),  # simulated time (mjData.time, kept in step)
        ("next_hold", np.float64),  # the hold clock's next update, s
        ("iteration", np.int64),  # iterations of this episode
        ("latest", np.float64),  # Gazebo world: the newest command, m/s
        ("steps", np.int64),  # Gazebo world: physics steps since the reset
        ("next_update", np.int64),  # Gazebo world: the diff-drive's next update, steps
        ("stepped", np.int64),  # Gazebo world: any physics step this session
        ("paused", np.int64),  # a learner's episode ended with physics paused
        ("paused_reset", np.int64),  # this episode's reset happened with physics paused
        ("stale", np.int64),  # Gazebo world: this episode's first iteration reads stale
        ("previous", np.float64),  # Gazebo world: the previous episode's last reading
        ("wk", np.int64),  # draws used of the wn drawn (row 0)
        ("wn", np.int64),
        ("gk", np.int64),  # draws used of the gn drawn (row 1)
        ("gn", np.int64),
        ("trace_on", np.int64),  # 1: each physics step's servo target goes into trace
        ("trace_n", np.int64),  # servo targets recorded
    ]
)

EPISODE = np.dtype(
    [
        ("k", np.int64),  # uniforms and random actions used of this chunk
        ("eps", np.float64),  # epsilon now
        ("shrink", np.float64),  # epsilon's factor per random action
        ("length", np.int64),  # iterations so far
        ("status", np.int64),  # RUNNING, LEFT or CAPPED
        ("paused", np.int64),  # 1: stopped after a step for the learner's update
        ("per_step", np.int64),  # 1: pause after every step that stays inside
        ("x", np.float64),  # the current reading
        ("s", np.int64),  # Q-learning: the current state
        ("goal", np.float64),  # a leaving iteration is penalised if length - 1 <= goal
        ("penalty", np.float64),
    ]
)

QTABLE = np.dtype(
    [
        ("alpha", np.float64),
        ("gamma", np.float64),
        ("watkins", np.int64),  # 1: Watkins' rule, 0: Eq. (1) as printed
        ("lo", np.float64),  # the first pitch bin's lower edge
        ("inv_w", np.float64),  # pitch bins per degree of reading
        ("top", np.int64),  # the last pitch bin
        ("n_rate", np.int64),  # pitch-rate bins (1: pitch only)
    ]
)

t = jit.types
F64, I64, BOOL = t.float64[::1], t.int64[::1], t.boolean[::1]
I64x2 = t.int64[:, ::1]
World, Episode, QTable = jit.records(WORLD), jit.records(EPISODE), jit.records(QTABLE)
#: (qpos, qvel, ctrl, draws, trace): the physics arrays an iteration reads and writes.
Physics = t.Tuple((F64, F64, F64, I64x2, F64))
#: The replay memory's arrays: (s, a, r, s', done), and (write position, size).
Memory = t.Tuple((F64, I64, F64, F64, BOOL))


def record_array(dtype: np.dtype) -> np.ndarray:
    """A one-element array of ``dtype`` records, zeroed, in the form the loops take: a
    plain array when compiled (numba's dispatcher types it in about a microsecond, a
    ``recarray`` in about twenty), a ``recarray`` when they run as Python (they read its
    fields as attributes). ``fields(array)`` reads and writes it by name from Python."""
    array = np.zeros(1, dtype)
    return array if MODE == "compiled" else array.view(np.recarray)


def fields(array: np.ndarray) -> np.record:
    """The record of a :func:`record_array`, its fields as attributes (a view: writes go
    to the array the loops read)."""
    return array.view(np.recarray)[0]


mj_step = jit.mujoco_function("mj_step")
mj_setState = jit.mujoco_function("mj_setState")


# --- the world ----------------------------------------------------------------------------
@jit.kernel(t.float64(t.float64, t.float64, t.float64, t.float64))
def pitch_deg(w: float, x: float, y: float, z: float) -> float:
    """Pitch (rotation about body y, Z-Y-X Euler) of a unit quaternion, degrees."""
    s = 2.0 * (w * y - z * x)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return math.asin(s) * RAD2DEG


@jit.kernel(t.float64(World, F64))
def fresh_reading(world, qpos) -> float:
    """The pitch now, in the scenario's reading: the authors' quaternion y * 180 / 3.14,
    or the true pitch in degrees."""
    w, i = world[0], world[0].quat
    if w.quat_y:
        return qpos[i + 2] * QUAT_Y_SCALE
    return pitch_deg(qpos[i], qpos[i + 1], qpos[i + 2], qpos[i + 3])


@jit.kernel(t.float64(World, F64))
def reading(world, qpos) -> float:
    """The reading the loop gets now. After a paused reset (the Gazebo world's stale first
    reading) the first reading is the previous episode's last, and so is the first
    iteration's when this episode drew it stale."""
    w = world[0]
    if w.paused_reset and (w.iteration == 0 or (w.iteration == 1 and w.stale)):
        return w.previous
    return fresh_reading(world, qpos)


@jit.kernel(t.float64(t.float64))
def clip_command(v: float) -> float:
    """The wheel command clipped to +-:data:`MAX_COMMAND` m/s."""
    return MAX_COMMAND if v > MAX_COMMAND else (-MAX_COMMAND if v < -MAX_COMMAND else v)


@jit.kernel(t.void(World, F64, t.float64))
def command(world, ctrl, v: float) -> None:
    """The loop publishes wheel command ``v`` (m/s): both servo targets become v / radius,
    unless the diff-drive plugin holds the previous one. In the Gazebo world the plugin
    takes the newest command at its next update (:func:`physics_steps`); elsewhere a
    command takes effect only once per ``hold_period`` of simulated time."""
    w = world[0]
    v = clip_command(v)
    if w.stepwise:
        w.latest = v
        if w.hold_steps:
            return
    elif w.hold_period > 0.0:
        if w.time + HOLD_TOLERANCE < w.next_hold:
            return
        w.next_hold += w.hold_period
    ctrl[0] = ctrl[1] = v / w.radius


@jit.kernel(t.void(World, Physics, t.int64))
def physics_steps(world, phys, n: int) -> None:
    """``n`` physics steps, each with the plugins' work before it: in the Gazebo world the
    diff-drive's update check (the newest command at each ``hold_steps``) and the planar
    move plugin's velocity reset (every ``qvel`` zeroed); then ``mj_step``."""
    w = world[0]
    _, qvel, ctrl, _, trace = phys
    k, due = w.steps, w.next_update
    for _ in range(n):
        if w.hold_steps and k >= due:
            ctrl[0] = ctrl[1] = w.latest / w.radius
            due += w.hold_steps
        if w.velocity_reset:
            qvel[:] = 0.0
        if w.trace_on:
            if w.trace_n < len(trace):
                trace[w.trace_n] = ctrl[0]
                w.trace_n += 1
            else:
                w.trace_on = 0
        mj_step(w.m, w.d)
        w.time += w.dt
        k += 1
    w.steps, w.next_update = k, due
    if n:
        w.stepped = 1


@jit.kernel(t.void(World, Physics, t.boolean))
def iteration_steps(world, phys, network: bool) -> None:
    """One iteration's physics: ``nstep`` steps, or in the Gazebo world the next drawn
    number of steps (the latency of the authors' ROS loop), drawn apart for an iteration
    whose action the network computed (``network``) when the world draws those apart."""
    w = world[0]
    n = w.nstep
    if network and w.gdrawn:
        n = phys[3][1, w.gk]
        w.gk += 1
    elif w.drawn:
        n = phys[3][0, w.wk]
        w.wk += 1
    physics_steps(world, phys, n)
    w.iteration += 1


@jit.kernel(t.boolean(World, t.float64))
def inside(world, x: float) -> bool:
    """True while ``|x| < limit``."""
    return -world[0].limit < x < world[0].limit


@jit.kernel(t.float64(World, Physics, t.float64, t.boolean, t.boolean))
def iterate(world, phys, v: float, network: bool, training: bool) -> float:
    """One iteration at command ``v`` m/s (``network``: the network computed it); returns
    the reading after it. The command is published before the iteration's physics steps,
    or, in an iteration of a learner's training loop (``training``) in a world whose
    training loop publishes after its steps (``publish_after``: the authors' cell 28),
    after them, right before the reading: the steps between two readings then run under
    the previous command."""
    if training and world[0].publish_after:
        iteration_steps(world, phys, network)
        command(world, phys[2], v)
    else:
        command(world, phys[2], v)
        iteration_steps(world, phys, network)
    return reading(world, phys[0])


@jit.kernel(
    t.Tuple((t.float64, t.boolean, t.boolean))(World, Physics, t.float64, t.boolean, t.boolean)
)
def advance(world, phys, v: float, network: bool, training: bool):
    """:func:`iterate`, then (reading, left the limit, reached the cap)."""
    x = iterate(world, phys, v, network, training)
    out = not inside(world, x)
    return x, out, (not out) and world[0].iteration >= world[0].cap


@jit.kernel(t.boolean(World, Episode, F64, t.boolean))
def needs_numbers(world, episode, u, network: bool) -> bool:
    """True if the next iteration needs a number not yet drawn: the learner's next chunk
    of uniforms and random actions, or the world's next iteration lengths (of a network's
    iterations too, for a learner whose greedy action is the network's)."""
    w = world[0]
    if episode[0].k == len(u) or (w.drawn and w.wk == w.wn):
        return True
    return network and w.gdrawn and w.gk == w.gn


# --- the learners -------------------------------------------------------------------------
@jit.kernel(t.int64(Episode, F64, I64))
def explore(episode, u, ra) -> int:
    """epsilon-greedy's random side: the chunk's next random action when its uniform is
    at most epsilon (epsilon then shrinks), else -1: act greedily."""
    e = episode[0]
    k = e.k
    e.k = k + 1
    if u[k] <= e.eps:
        e.eps *= e.shrink
        return ra[k]
    return -1


@jit.kernel(t.void(t.float64[:, ::1], I64, t.int64, t.int64, t.float64))
def keep_greedy(q, pi, s: int, a: int, old: float) -> None:
    """pi(s) stays an arg-max of Q(s, .) after Q(s, a) changed from ``old``; the incumbent
    action keeps ties (the first arg-max replaces it only when it is beaten)."""
    best = pi[s]
    if a == best:
        if q[s, a] < old:
            arg = 0
            for i in range(1, q.shape[1]):
                if q[s, i] > q[s, arg]:
                    arg = i
            if q[s, best] < q[s, arg]:
                pi[s] = arg
    elif q[s, a] > q[s, best]:
        pi[s] = a


@jit.kernel(t.void(QTable, t.float64[:, ::1], I64, t.int64, t.int64, t.float64, t.int64))
def q_update(table, q, pi, s: int, a: int, reward: float, s2: int) -> None:
    """One update of Q(s, a) (Algorithm 1): the target is ``reward`` at the terminal update
    (``s2 < 0``), else ``reward + gamma Q(s', pi(s'))``; Watkins' rule moves Q(s, a) by
    ``alpha (target - Q)``, Eq. (1) as printed by ``alpha target``."""
    p = table[0]
    old = q[s, a]
    target = reward if s2 < 0 else reward + p.gamma * q[s2, pi[s2]]
    q[s, a] = old + p.alpha * (target - old) if p.watkins else old + p.alpha * target
    keep_greedy(q, pi, s, a, old)


@jit.kernel(t.int64(QTable, F64, t.float64, t.float64))
def q_state(table, edges, x: float, rate: float) -> int:
    """The discrete state of reading ``x`` (and pitch rate ``rate``, deg/s): pitch bin ``i``
    covers ``[lo + i w, lo + (i + 1) w)``, readings beyond the edges go to the edge bins;
    with rate bins, state ``i * n_rate + j``, ``j`` the rate's bin among ``edges``."""
    p = table[0]
    v = (x - p.lo) * p.inv_w
    i = 0 if v < 0.0 else (p.top if v >= p.top else int(v))
    if p.n_rate == 1:
        return i
    return i * p.n_rate + np.searchsorted(edges, rate, side="right")


@jit.kernel(t.int64(World, Physics, Episode, F64, I64, F64, QTable, t.float64[:, ::1], I64, F64))
def q_episode(world, phys, episode, u, ra, commands, table, q, pi, edges) -> int:
    """Tabular Q-learning's episode (Algorithm 1) until it ends or needs numbers;
    returns the status."""
    e = episode[0]
    while e.status == RUNNING:
        if needs_numbers(world, episode, u, False):
            return e.status
        e.length += 1
        a = explore(episode, u, ra)
        s = e.s
        if a < 0:
            a = pi[s]
        x = iterate(world, phys, commands[a], False, True)
        e.x = x
        if not inside(world, x):
            e.status = LEFT
            if e.length - 1 <= e.goal:  # the total reward so far: 1 per iteration inside
                q_update(table, q, pi, s, a, e.penalty, -1)
            return e.status
        rate = phys[1][world[0].rate_index] * RAD2DEG
        s2 = q_state(table, edges, x, rate)
        q_update(table, q, pi, s, a, 1.0, s2)
        e.s = s2
        if e.length >= world[0].cap:
            e.status = CAPPED
    return e.status


@jit.kernel(t.void(Memory, I64, t.float64, t.int64, t.float64, t.float64, t.boolean))
def remember(memory, at, s: float, a: int, r: float, s2: float, done: bool) -> None:
    """Stores one experience in the replay ring buffer, overwriting the oldest when full
    (a deque of maxlen); ``at`` holds the write position and the size."""
    ms, ma, mr, ms2, mdone = memory
    p = at[0]
    ms[p], ma[p], mr[p], ms2[p], mdone[p] = s, a, r, s2, done
    at[0] = (p + 1) % len(ms)
    if at[1] < len(ms):
        at[1] += 1


@jit.kernel(t.int64(F64, I64, t.float64))
def greedy_action(cuts, acts, x: float) -> int:
    """The greedy action of reading ``x`` from the network's exact greedy segments."""
    return acts[np.searchsorted(cuts, x, side="right")]


@jit.kernel(t.int64(World, Physics, Episode, F64, I64, F64, F64, I64, Memory, I64))
def dqn_episode(world, phys, episode, u, ra, commands, cuts, acts, memory, at) -> int:
    """The DQN's episode (Algorithm 2) until it ends, needs numbers or (with per-step
    updates) pauses after a step for the update; every transition into the replay
    memory. Returns the status."""
    e = episode[0]
    while e.status == RUNNING and not e.paused:
        if needs_numbers(world, episode, u, True):
            return e.status
        e.length += 1
        a = explore(episode, u, ra)
        x = e.x
        network = a < 0
        if network:
            a = greedy_action(cuts, acts, x)
        x2 = iterate(world, phys, commands[a], network, True)
        e.x = x2
        if not inside(world, x2):
            e.status = LEFT
            if e.length - 1 <= e.goal:  # the total reward so far, as in Q-learning
                remember(memory, at, x, a, e.penalty, x2, True)
            return e.status
        remember(memory, at, x, a, 1.0, x2, False)
        if e.length >= world[0].cap:
            e.status = CAPPED
        if e.per_step:
            e.paused = 1
    return e.status


# --- the bare physics ---------------------------------------------------------------------
@jit.kernel(t.void(World, Physics, t.float64[:, ::1], I64, t.int64))
def replay(world, phys, starts, offsets, spec: int) -> None:
    """Recorded physics and nothing else: for each episode ``i``, the integration state
    ``starts[i]`` (``mj_setState`` with ``spec``), then per recorded step its servo target
    ``trace[j]`` (``offsets[i] <= j < offsets[i + 1]``), the velocity reset if the world
    has one, and ``mj_step``."""
    w = world[0]
    _, qvel, ctrl, _, trace = phys
    for i in range(len(starts)):
        mj_setState(w.m, w.d, starts[i].ctypes.data, spec)
        for j in range(offsets[i], offsets[i + 1]):
            ctrl[0] = ctrl[1] = trace[j]
            if w.velocity_reset:
                qvel[:] = 0.0
            mj_step(w.m, w.d)


#: ``compiled`` or ``python``: how the loops run in this process.
MODE = jit.compile_module(globals(), __file__)
