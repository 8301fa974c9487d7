#!/usr/bin/python3
"""ODE cross-check: the URDF robot in the authors' velocity-reset world, in the engine Gazebo ran.

Runs under Debian's system Python (``/usr/bin/python3``) with Debian's ``python3-pyode``
(libode 0.16, double precision) and ``python3-numpy``; it does not import the
``replication`` package (whose ``__init__`` needs the venv). The robot's numbers come from
``replication/model.py`` itself, executed as a standalone module file (it only imports
``dataclasses``), so there is one source of them. ``make cross-check-ode`` runs this script,
then the MuJoCo side (:mod:`replication.crosscheck`) and prints both side by side::

    /usr/bin/python3 tools/ode_crosscheck.py --out build/cross-check-ode/ode.json [--quick]

What it measures (each printed and written to the JSON):

(a) ``quantum``: the per-physics-step change of the chassis quaternion's y component with
    every link's velocity zeroed before each step (``gazebo_ros_planar_move`` on a zero
    ``cmd_vel2``) and both wheel motors targeting v / r for v = +-10 and +-200 m/s, at
    fmax 5 N m (the diff-drive plugin's default ``wheelTorque``) and 10 N m (the URDF's
    unread ``<torque>``): median (the quantum: the change most steps make), mean and
    standard deviation over steps 6-25 after the start.
(b) ``gravity``: the same with target 0 (the motors hold the wheels; gravity alone).
(c) ``fall``: free dynamics (no velocity reset), target 0, fmax 5 N m: physics steps until
    |true pitch| > 5 deg from 0, +2 and -2 deg.

The world, as Gazebo classic builds it (sources are files/functions of gazebo-classic,
sdformat and gazebo_models; the numbers are the SDF defaults the authors' launch files
leave untouched):

=====================================  ===================  ==========================================
setting                                value                source
=====================================  ===================  ==========================================
step                                   1 ms, ``quickStep``  sdformat ``sdf/1.6/physics.sdf``:
                                                            ``max_step_size`` 0.001, ``ode/solver/type``
                                                            quick; ``ODEPhysics::Load`` ->
                                                            ``dWorldQuickStep``
quickstep iterations                   50                   ``physics.sdf`` ``iters`` 50;
                                                            ``ODEPhysics::Load``
                                                            (``dWorldSetQuickStepNumIterations``)
SOR over-relaxation w                  1.3                  ``physics.sdf`` ``sor`` 1.3;
                                                            ``ODEPhysics::Load`` (``dWorldSetQuickStepW``)
                                                            (pyode has no setter: set through the
                                                            same libode by ctypes, read back)
global ERP / CFM                       0.2 / 0              ``physics.sdf`` ``constraints/erp``,
                                                            ``cfm``; ``ODEPhysics::Load``
contact_max_correcting_vel             100 m/s              ``physics.sdf``; ``ODEPhysics::Load``
contact_surface_layer                  0.001 m              ``physics.sdf``; ``ODEPhysics::Load``
world damping (linear, angular)        1e-4, 1e-4           ``ODEPhysics::Load``: ``dWorldSetDamping``
gravity                                (0, 0, -9.8)         sdformat ``sdf/1.6/world.sdf`` default
auto-disable                           off for this robot   ``ODEPhysics::Load`` enables it, but
                                                            "models with joints are excluded"
contact soft ERP, CFM                  dt kp/(dt kp + kd),  ``ODEPhysics::Collide``
                                       1/(dt kp + kd)       (``gazebo/physics/ode/ODEPhysics.cc``),
                                                            with kp = 1 / (1/kp1 + 1/kp2) and
                                                            kd = kd1 + kd2 of the two surfaces
wheel surface                          kp 1000, kd 10       URDF ``<gazebo>`` of the wheels
ground surface                         kp 1e12, kd 1        sdformat ``sdf/1.6/surface.sdf`` defaults
                                                            (gazebo_models ``ground_plane/model.sdf``
                                                            sets only friction)
=> contact                             kp 1000, kd 11:      soft_erp = soft_cfm = 1/12
friction mu / mu2                      min(0.9, 100) = 0.9  ``ODEPhysics::Collide``: ``std::min`` of
                                       min(0.65, 50) = 0.65 both surfaces; ground mu 100, mu2 50
                                                            (``ground_plane/model.sdf``)
contact mode                           Mu2 | SoftERP |      ``ODEPhysics::Collide`` sets
                                       SoftCFM | Bounce |   Bounce|Mu2|SoftERP|SoftCFM|Approx1|Slip1|
                                       Approx1_1|Approx1_2  Slip2 (bounce 0, slip 0: surface.sdf)
                                       | Slip1 | Slip2
friction directions                    ODE's dPlaneSpace    no ``fdir1`` in the URDF, so
                                       of the normal        ``dContactFDir1`` is not set: for a
                                                            horizontal floor t1 = -y (the axle),
                                                            t2 = +x (rolling), so **mu 0.9 acts
                                                            along the axle and mu2 0.65 along the
                                                            rolling direction** (checked at run time)
wheel motor                            dParamVel v / r,     ``gazebo_ros_diff_drive``:
                                       dParamFMax           ``SetParam("fmax", 0, wheel_torque)``,
                                                            ``SetParam("vel", 0, v / r)``
self-collision                         none                 model ``self_collide`` false: only
                                                            link-floor pairs are collided
=====================================  ===================  ==========================================

Joint parameter indices: pyode 1.2.0's ``ParamFMax`` (3) predates ODE's ``dParamLoVel`` /
``dParamHiVel``; in libode 0.16 (``include/ode/common.h``, ``D_ALL_PARAM_NAMES``) the order is
LoStop 0, HiStop 1, Vel 2, LoVel 3, HiVel 4, FMax 5, so this script sets index 2 (``dParamVel``,
which ``dxJointLimitMotor::set`` copies into lo_vel and hi_vel) and index 5 (FMax), and
checks both by reading them back (after writing pyode's ``ParamFMax``, index 3, which must
leave them alone) before any measurement.

The body frames follow Gazebo: each ODE body sits at its link's centre of mass (the
chassis 0.0375 m ahead of its box centre), the collision geoms are offset from it
(``ODELink::Init``: "always relative to the CoM"). Hinges attach (child wheel, parent
chassis), axis the chassis y axis, so the joint rate is wheel minus chassis spin about +y,
as MuJoCo's hinge ``qvel``.

Start (:meth:`Robot.settle`): the robot is placed upright at rest with its mean axle at
the static sink of the soft contact (weight / (4 contacts x kp) plus the surface layer:
ODE's cylinder-plane collider gives two rim points per wheel), then stepped in the
velocity-reset world with the motors holding the wheels (target 0, fmax 5 N m), the
chassis set back to exactly 0 pitch about the axle at the new axle height after every step
(gravity alone would pitch it by ~6e-6 q_y per step), until the axle moves less than
1e-9 m in a step (about 730 steps of 1 ms; the sink is 2.076 mm, first guess 2.135 mm).
Every measurement starts from that axle height, pitched about the axle, at rest, in a
world of its own with libode's random generator seeded to 0 (quickstep reorders constraint
rows at random; other seeds move the gravity quantum by ~0.04 %, the saturated ones not at
all). The number of settle steps and the last step's motion are written to the JSON.

Not reproduced: Gazebo's ODE fork (``deps/opende``) differs from libode 0.16 in its
quickstep: it solves the contact problem twice, with and without the ERP correction
(``rhs_erp`` / ``rhs``, the latter capped at the body ``max_vel`` 0.01 m/s, the SDF default),
moves positions with the ERP solution and keeps the velocities of the capped one
(``quickstep.cpp``, "revert lvel and avel with the non-erp version of caccel"), and it
scales contact SOR by 0.25. In the velocity-reset world the velocities are discarded before
the next step, so only the position update (the uncapped solution, as here) matters; the
free-dynamics fall times (c) may differ from Gazebo's by this split.

What it finds (``make cross-check-ode``, README "Other targets"): with saturated motors the
quantum is the free-floating counter-rotation of chassis and wheels, 2 fmax dt^2 / I_frame
(I_frame 0.01151 kg m^2, the pitch inertia about the robot's centre of mass without wheel
spin): 4.34e-4 at 5 N m, the authors' trace, 8.69e-4 at 10 N m, in ODE and MuJoCo alike.
The floor barely matters: the turning chassis drives the axle down (v > 0) or up (v < 0)
by ~35 um per step, and ODE's soft contact, started from rest every step, lets the wheels
sink (v > 0, ~3 mm) or lift off (v < 0) rather than push back. With zero command ODE
rolls the locked robot rigidly about the contact point (5.85e-6 per step, the analytic
rigid-rolling value).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import ode

ROOT = Path(__file__).resolve().parent.parent
MODEL_FILE = ROOT / "replication" / "model.py"


def load_numbers():
    """``replication/model.py`` as a standalone module (the URDF numbers)."""
    spec = importlib.util.spec_from_file_location("_urdf_numbers", MODEL_FILE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolves the module by name
    spec.loader.exec_module(mod)
    return mod


M = load_numbers()

# --- Gazebo classic's ODE world (see the table in the docstring) ---------------------------
DT = 0.001
QUICKSTEP_ITERS = 50
SOR_W = 1.3
GLOBAL_ERP = 0.2
GLOBAL_CFM = 0.0
CONTACT_MAX_CORRECTING_VEL = 100.0
CONTACT_SURFACE_LAYER = 0.001
WORLD_DAMPING = 1e-4
GRAVITY = 9.8
GROUND_KP = 1e12
GROUND_KD = 1.0
GROUND_MU, GROUND_MU2 = 100.0, 50.0
CHASSIS_KP, CHASSIS_KD, CHASSIS_MU = 1e12, 1.0, 1.0  # no <gazebo> surface for the chassis

#: libode 0.16 joint parameter indices (include/ode/common.h); pyode's constants are older.
D_PARAM_VEL = 2
D_PARAM_LO_VEL = 3
D_PARAM_FMAX = 5

#: Gazebo's contact mode flags, as libode 0.16 numbers them (include/ode/contact.h).
D_CONTACT_MU2 = 0x001
D_CONTACT_BOUNCE = 0x004
D_CONTACT_SOFT_ERP = 0x008
D_CONTACT_SOFT_CFM = 0x010
D_CONTACT_SLIP1 = 0x100
D_CONTACT_SLIP2 = 0x200
D_CONTACT_APPROX1_1 = 0x1000
D_CONTACT_APPROX1_2 = 0x2000
CONTACT_MODE = (
    D_CONTACT_MU2
    | D_CONTACT_BOUNCE
    | D_CONTACT_SOFT_ERP
    | D_CONTACT_SOFT_CFM
    | D_CONTACT_SLIP1
    | D_CONTACT_SLIP2
    | D_CONTACT_APPROX1_1
    | D_CONTACT_APPROX1_2
)

SETTLE_MAX_STEPS = 5000
SETTLE_TOL = 1e-9  # m of axle motion per step
SETTLE_CONTACTS = 4  # ODE's cylinder-plane collider: two rim points per wheel
QUANTUM_STEPS = 25  # steps per quantum run
QUANTUM_SKIP = 5  # the first steps, excluded from the steady value
COMMANDS = (10.0, -10.0, 200.0, -200.0)  # m/s, both wheels at v / r
TORQUES = (5.0, 10.0)  # N m: plugin default wheelTorque, URDF <torque>
TILTS = (0.0, 2.0, -2.0)  # deg, fall starts
FALL_LIMIT_DEG = 5.0
FALL_CAP = 3000


def gazebo_soft_contact(kp1: float, kd1: float, kp2: float, kd2: float, dt: float = DT):
    """(soft_erp, soft_cfm, kp, kd) as ``ODEPhysics::Collide`` combines two surfaces."""
    kp = 1.0 / (1.0 / kp1 + 1.0 / kp2)
    kd = kd1 + kd2
    return dt * kp / (dt * kp + kd), 1.0 / (dt * kp + kd), kp, kd


WHEEL_ERP, WHEEL_CFM, WHEEL_KP, WHEEL_KD = gazebo_soft_contact(
    M.CONTACT_KP, M.CONTACT_KD, GROUND_KP, GROUND_KD
)
CHASSIS_ERP, CHASSIS_CFM, _, _ = gazebo_soft_contact(CHASSIS_KP, CHASSIS_KD, GROUND_KP, GROUND_KD)

# --- libode through ctypes, for what pyode does not expose ---------------------------------
_LIBODE = ctypes.CDLL("libode.so.8")
_LIBODE.dWorldSetQuickStepW.argtypes = [ctypes.c_void_p, ctypes.c_double]
_LIBODE.dWorldGetQuickStepW.argtypes = [ctypes.c_void_p]
_LIBODE.dWorldGetQuickStepW.restype = ctypes.c_double
_LIBODE.dWorldGetQuickStepNumIterations.argtypes = [ctypes.c_void_p]
_LIBODE.dWorldGetQuickStepNumIterations.restype = ctypes.c_int
_LIBODE.dGetConfiguration.restype = ctypes.c_char_p
_LIBODE.dRandSetSeed.argtypes = [ctypes.c_ulong]


def _world_id(world: ode.World) -> int:
    """The ``dWorldID`` inside a pyode World (the first field after the object header),
    validated by setting an unusual iteration count through pyode and reading it back
    through libode."""
    ptr = ctypes.c_void_p.from_address(id(world) + object.__basicsize__).value
    world.setQuickStepNumIterations(37)
    if not ptr or _LIBODE.dWorldGetQuickStepNumIterations(ptr) != 37:
        raise RuntimeError("could not locate the dWorldID inside pyode's World")
    return ptr


def _rot_y(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_x_quarter() -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) turning a cylinder's z axis onto y (a wheel's axle)."""
    h = math.sqrt(0.5)
    return (h, -h, 0.0, 0.0)


def true_pitch_deg(w: float, x: float, y: float, z: float) -> float:
    """Pitch (rotation about body y, Z-Y-X Euler) of a unit quaternion, degrees (as
    ``replication.env.true_pitch_deg``)."""
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    return math.degrees(math.asin(s))


class Robot:
    """The URDF robot on Gazebo's floor in a libode world with Gazebo's settings."""

    def __init__(self, fmax: float = 5.0, com_x: float = M.CHASSIS_COM_X_URDF, seed: int = 0):
        # quickstep reorders the constraint rows at random (RANDOMLY_REORDER_CONSTRAINTS)
        # with libode's global generator; Gazebo seeds it too (``ODEPhysics::SetSeed``).
        _LIBODE.dRandSetSeed(seed)
        self.world = ode.World()
        wid = _world_id(self.world)
        self.world.setGravity((0.0, 0.0, -GRAVITY))
        self.world.setERP(GLOBAL_ERP)
        self.world.setCFM(GLOBAL_CFM)
        self.world.setQuickStepNumIterations(QUICKSTEP_ITERS)
        _LIBODE.dWorldSetQuickStepW(wid, SOR_W)
        self.sor_w = _LIBODE.dWorldGetQuickStepW(wid)
        self.world.setContactMaxCorrectingVel(CONTACT_MAX_CORRECTING_VEL)
        self.world.setContactSurfaceLayer(CONTACT_SURFACE_LAYER)
        self.world.setLinearDamping(WORLD_DAMPING)
        self.world.setAngularDamping(WORLD_DAMPING)
        self.world.setAutoDisableFlag(False)
        self.space = ode.SimpleSpace()
        self.floor = ode.GeomPlane(self.space, (0.0, 0.0, 1.0), 0.0)
        self.group = ode.JointGroup()
        self.com_x = com_x

        hx, hy, hz = M.CHASSIS_HALF_SIZE
        self.chassis = ode.Body(self.world)
        mass = ode.Mass()
        ixx, iyy, izz = M.CHASSIS_INERTIA
        mass.setParameters(M.CHASSIS_MASS, 0.0, 0.0, 0.0, ixx, iyy, izz, 0.0, 0.0, 0.0)
        self.chassis.setMass(mass)
        self.box = ode.GeomBox(self.space, (2 * hx, 2 * hy, 2 * hz))
        self.box.setBody(self.chassis)
        self.box.setOffsetPosition((-com_x, 0.0, 0.0))  # geom relative to the CoM

        # Wheel centres in the chassis-origin frame (URDF joints are on base_footprint,
        # 0.001 m below the chassis origin).
        self.wheel_local = [
            np.array([p[0], p[1], p[2] - M.CHASSIS_ABOVE_FOOTPRINT])
            for p in (M.LEFT_WHEEL_POS, M.RIGHT_WHEEL_POS)
        ]
        self.axle_local = 0.5 * (self.wheel_local[0] + self.wheel_local[1])
        self.axle_local[1] = 0.0
        self.wheels, self.wheel_geoms, self.hinges = [], [], []
        wixx, wiyy, wizz = M.WHEEL_INERTIA
        for _ in range(2):
            body = ode.Body(self.world)
            wm = ode.Mass()
            wm.setParameters(M.WHEEL_MASS, 0.0, 0.0, 0.0, wixx, wiyy, wizz, 0.0, 0.0, 0.0)
            body.setMass(wm)
            geom = ode.GeomCylinder(self.space, M.WHEEL_RADIUS, M.WHEEL_LENGTH)
            geom.setBody(body)
            geom.setOffsetQuaternion(_rot_x_quarter())
            self.wheels.append(body)
            self.wheel_geoms.append(geom)
        self.total_mass = M.CHASSIS_MASS + 2 * M.WHEEL_MASS
        self.place(0.0, M.WHEEL_RADIUS)
        for body in self.wheels:
            hinge = ode.HingeJoint(self.world)
            hinge.attach(body, self.chassis)  # Gazebo: (child, parent)
            hinge.setAnchor(body.getPosition())
            hinge.setAxis(tuple(self._rot[:, 1]))
            self.hinges.append(hinge)
        self.set_fmax(fmax)
        self.set_target(0.0)
        self._check_params()

    # --- state ---------------------------------------------------------------------------
    def place(self, pitch_deg: float, axle_z: float) -> None:
        """Places the robot at rest, pitched about its mean axle, the axle at ``axle_z``."""
        self._rot = _rot_y(math.radians(pitch_deg))
        origin = np.array([0.0, 0.0, axle_z]) - self._rot @ self.axle_local
        rot9 = tuple(self._rot.reshape(-1))
        self.chassis.setPosition(tuple(origin + self._rot @ np.array([self.com_x, 0.0, 0.0])))
        self.chassis.setRotation(rot9)
        for body, local in zip(self.wheels, self.wheel_local, strict=True):
            body.setPosition(tuple(origin + self._rot @ local))
            body.setRotation(rot9)
        self.zero_velocities()

    def zero_velocities(self) -> None:
        """``gazebo_ros_planar_move`` with a zero command: every link's velocity to zero."""
        for body in (self.chassis, *self.wheels):
            body.setLinearVel((0.0, 0.0, 0.0))
            body.setAngularVel((0.0, 0.0, 0.0))

    def quat(self) -> tuple[float, float, float, float]:
        return self.chassis.getQuaternion()

    def pitch_deg(self) -> float:
        return true_pitch_deg(*self.quat())

    def axle_z(self) -> float:
        return 0.5 * (self.wheels[0].getPosition()[2] + self.wheels[1].getPosition()[2])

    # --- motors --------------------------------------------------------------------------
    def set_fmax(self, fmax: float) -> None:
        for hinge in self.hinges:
            hinge.setParam(D_PARAM_FMAX, fmax)
        self.fmax = fmax

    def set_target(self, v: float) -> None:
        """Both wheel motors to v / r rad/s (the diff-drive's ``SetParam("vel", ...)``)."""
        for hinge in self.hinges:
            hinge.setParam(D_PARAM_VEL, v / M.WHEEL_RADIUS)

    def _check_params(self) -> None:
        """Index 5 is FMax and 2 is Vel on this libode; pyode's ParamFMax (3) is neither."""
        hinge = self.hinges[0]
        hinge.setParam(D_PARAM_FMAX, 1.25)
        hinge.setParam(D_PARAM_VEL, 3.5)
        hinge.setParam(ode.ParamFMax, 9.0)  # pyode's "FMax": libode 0.16's dParamLoVel
        got = (hinge.getParam(D_PARAM_FMAX), hinge.getParam(D_PARAM_VEL))
        if got != (1.25, 3.5):
            raise RuntimeError(f"libode joint parameter indices are not 0.16's: {got}")
        if ode.ParamFMax == D_PARAM_FMAX:  # a fixed pyode would make the note obsolete
            print("note: pyode's ParamFMax already is libode 0.16's dParamFMax", file=sys.stderr)
        hinge.setParam(ode.ParamFMax, 0.0)
        self.set_fmax(self.fmax)
        self.set_target(0.0)

    # --- stepping ------------------------------------------------------------------------
    def _collide(self) -> int:
        self.group.empty()
        n = 0
        for geom, body in zip(self.wheel_geoms, self.wheels, strict=True):
            for c in ode.collide(geom, self.floor):
                c.setMode(CONTACT_MODE)
                c.setMu(min(M.WHEEL_MU1, GROUND_MU))
                c.setMu2(min(M.WHEEL_MU2, GROUND_MU2))
                c.setBounce(0.0)
                c.setBounceVel(1e5)
                c.setSoftERP(WHEEL_ERP)
                c.setSoftCFM(WHEEL_CFM)
                c.setSlip1(0.0)
                c.setSlip2(0.0)
                ode.ContactJoint(self.world, self.group, c).attach(body, None)
                n += 1
        for c in ode.collide(self.box, self.floor):
            c.setMode(CONTACT_MODE)
            c.setMu(min(CHASSIS_MU, GROUND_MU))
            c.setMu2(min(CHASSIS_MU, GROUND_MU2))
            c.setSoftERP(CHASSIS_ERP)
            c.setSoftCFM(CHASSIS_CFM)
            ode.ContactJoint(self.world, self.group, c).attach(self.chassis, None)
            n += 1
        return n

    def step(self, velocity_reset: bool) -> None:
        """One Gazebo world update: plugins (velocity reset), collision, quickstep."""
        if velocity_reset:
            self.zero_velocities()
        self._collide()
        self.world.quickStep(DT)

    def contacts(self) -> list:
        """The wheel-floor contact geometries of the current pose."""
        return [c for g in self.wheel_geoms for c in ode.collide(g, self.floor)]

    def settle(self, max_steps: int = SETTLE_MAX_STEPS, tol: float = SETTLE_TOL) -> dict:
        """Upright at rest on the floor at the velocity-reset world's sink; see the module
        docstring. Returns how it went (written to the JSON)."""
        sink0 = self.total_mass * GRAVITY / (SETTLE_CONTACTS * WHEEL_KP) + CONTACT_SURFACE_LAYER
        self.place(0.0, M.WHEEL_RADIUS - sink0)
        fmax = self.fmax
        self.set_fmax(5.0)
        self.set_target(0.0)
        z = self.axle_z()
        dz, steps, drift = float("inf"), 0, 0.0
        while steps < max_steps and not (steps >= 100 and abs(dz) < tol):
            self.step(velocity_reset=True)
            steps += 1
            drift = max(drift, abs(self.pitch_deg()))
            dz, z = self.axle_z() - z, self.axle_z()
            self.place(0.0, z)  # re-level about the axle, at rest
        self.set_fmax(fmax)
        self.settled_axle_z = z
        self.place(0.0, z)
        return {
            "steps": steps,
            "contacts": len(self.contacts()),
            "initial_sink_m": sink0,
            "settled_sink_m": M.WHEEL_RADIUS - z,
            "last_step_dz_m": dz,
            "max_pitch_per_step_deg": drift,
        }

    @classmethod
    def settled_at(cls, axle_z: float, fmax: float = 5.0) -> Robot:
        """A new world with the robot at a settled axle height (each measurement gets its
        own, so that no solver state, e.g. warm-started joint forces, carries over)."""
        robot = cls(fmax=fmax)
        robot.settled_axle_z = axle_z
        robot.reset(0.0)
        return robot

    def reset(self, pitch_deg: float = 0.0) -> None:
        """Back to the settled start (pitched about the axle), at rest."""
        self.place(pitch_deg, self.settled_axle_z)


# --- measurements ----------------------------------------------------------------------------
def _stats(values) -> dict:
    a = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(a)),
        "mean": float(a.mean()),
        "std": float(a.std()),
        "min": float(a.min()),
        "max": float(a.max()),
        "n": int(a.size),
    }


def quantum(
    robot: Robot, v: float, fmax: float, steps: int = QUANTUM_STEPS, skip: int = QUANTUM_SKIP
):
    """Per-step change of the chassis quaternion y in the velocity-reset world."""
    robot.reset(0.0)
    robot.set_fmax(fmax)
    robot.set_target(v)
    qy = [robot.quat()[2]]
    for _ in range(steps):
        robot.step(velocity_reset=True)
        qy.append(robot.quat()[2])
    dq = np.diff(qy)
    out = _stats(dq[skip:])
    out["first"] = [float(x) for x in dq[:skip]]
    robot.set_target(0.0)
    return out


def fall_steps(robot: Robot, tilt: float, fmax: float = 5.0, cap: int = FALL_CAP) -> int:
    """Free dynamics, target 0: steps until |true pitch| > the limit (cap if never)."""
    robot.reset(tilt)
    robot.set_fmax(fmax)
    robot.set_target(0.0)
    for n in range(1, cap + 1):
        robot.step(velocity_reset=False)
        if abs(robot.pitch_deg()) > FALL_LIMIT_DEG:
            return n
    return cap


def friction_directions(robot: Robot) -> list:
    """ODE's dPlaneSpace of each wheel contact normal: which world axis gets mu and mu2."""
    out = []
    for c in robot.contacts()[:1]:
        pos, normal, depth, _, _ = c.getContactGeomParams()
        n = np.asarray(normal, dtype=float)
        # dPlaneSpace (odemath.cpp) for |n_z| > sqrt(1/2): p = (0, -n_z, n_y) / |(n_y, n_z)|
        a = n[1] ** 2 + n[2] ** 2
        k = 1.0 / math.sqrt(a)
        t1 = np.array([0.0, -n[2] * k, n[1] * k])
        t2 = np.array([a * k, -n[0] * t1[2], n[0] * t1[1]])
        out.append({"normal": n.tolist(), "t1_mu": t1.tolist(), "t2_mu2": t2.tolist()})
    return out


def measure(quick: bool = False) -> dict:
    """All measurements; ``quick``: only the saturated quanta at 5 N m and gravity."""
    t0 = time.perf_counter()
    robot = Robot(fmax=5.0)
    settle = robot.settle()
    z = robot.settled_axle_z

    def new(fmax: float) -> Robot:
        return Robot.settled_at(z, fmax)

    torques = (5.0,) if quick else TORQUES
    quanta = {}
    for fmax in torques:
        for v in COMMANDS:
            quanta[f"{fmax:g}/{v:+g}"] = {"fmax": fmax, "v": v, **quantum(new(fmax), v, fmax)}
    gravity = {f"{f:g}": {"fmax": f, **quantum(new(f), 0.0, f)} for f in torques}
    falls = {} if quick else {f"{t:+g}": fall_steps(new(5.0), t) for t in TILTS}
    return {
        "engine": "ODE",
        "libode": _LIBODE.dGetConfiguration().decode(),
        "pyode_ParamFMax": ode.ParamFMax,
        "settings": {
            "dt": DT,
            "quickstep_iterations": QUICKSTEP_ITERS,
            "sor_w": robot.sor_w,
            "erp": GLOBAL_ERP,
            "cfm": GLOBAL_CFM,
            "contact_max_correcting_vel": CONTACT_MAX_CORRECTING_VEL,
            "contact_surface_layer": CONTACT_SURFACE_LAYER,
            "world_damping": WORLD_DAMPING,
            "gravity": GRAVITY,
            "contact_kp": WHEEL_KP,
            "contact_kd": WHEEL_KD,
            "soft_erp": WHEEL_ERP,
            "soft_cfm": WHEEL_CFM,
            "mu_t1": min(M.WHEEL_MU1, GROUND_MU),
            "mu2_t2": min(M.WHEEL_MU2, GROUND_MU2),
            "contact_mode": CONTACT_MODE,
            "dRandSetSeed": 0,
        },
        "friction_directions": friction_directions(robot),
        "settle": settle,
        "quantum": quanta,
        "gravity": gravity,
        "fall": falls,
        "fall_fmax": 5.0,
        "protocol": {
            "quantum_steps": QUANTUM_STEPS,
            "quantum_skip": QUANTUM_SKIP,
            "fall_limit_deg": FALL_LIMIT_DEG,
        },
        "seconds": time.perf_counter() - t0,
    }


def print_summary(res: dict) -> None:
    s = res["settle"]
    print(f"ODE ({res['libode']}), SOR w {res['settings']['sor_w']:g}")
    print(
        f"settled in {s['steps']} steps: {s['contacts']} wheel contacts, sink "
        f"{s['settled_sink_m'] * 1e3:.4f} mm (first guess {s['initial_sink_m'] * 1e3:.4f}), "
        f"last dz {s['last_step_dz_m']:.1e} m"
    )
    for fd in res["friction_directions"]:
        print(
            f"friction: mu along {np.round(fd['t1_mu'], 3)}, mu2 along {np.round(fd['t2_mu2'], 3)}"
        )
    print("per-step change of q_y, velocity reset (steps 6-25: median, mean +- std):")
    for q in (*res["quantum"].values(), *res["gravity"].values()):
        print(
            f"  fmax {q['fmax']:>4g} N m  v {q.get('v', 0.0):+6g} m/s: {q['median']:+.4e}, "
            f"{q['mean']:+.4e} +- {q['std']:.1e}"
        )
    for tilt, n in res["fall"].items():
        print(f"free fall from {tilt} deg, target 0: |pitch| > 5 deg after {n} steps")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, help="write the measurements as JSON here")
    p.add_argument("--quick", action="store_true", help="only the saturated quanta at 5 N m")
    args = p.parse_args(argv)
    res = measure(quick=args.quick)
    print_summary(res)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
