"""The MuJoCo side of the ODE cross-check (``tools/ode_crosscheck.py``), and the comparison.

The authors' Gazebo world resets every link's velocity to zero before each physics step
(``gazebo_ros_planar_move`` on an unused ``cmd_vel2``; ``shared/reference/original-setup.md``,
"The second drive plugin"). ``tools/ode_crosscheck.py`` builds the URDF robot in ODE, the
engine Gazebo classic ran, with Gazebo's settings; this module measures the same things
with the project's own MuJoCo model, one physics step per iteration of the environment's
own world (its velocity reset is the planar-move plugin's: every ``qvel`` zeroed before
each step), and prints one table::

    measurement | ODE | MuJoCo | ratio (ODE / MuJoCo)

Measurements (the same protocol on both sides, see :data:`PROTOCOL`):

* ``quantum``: per-step change of the chassis quaternion's y with the velocity reset and
  both servo targets at v / r, v = +-10 and +-200 m/s, torque limit 5 and 10 N m (median,
  mean and standard deviation over steps 6-25 from upright at rest);
* ``gravity``: the same with target 0 (the servo holds the wheels; gravity alone);
* ``fall``: free dynamics (no reset), target 0, torque limit 5 N m: physics steps until
  |true pitch| > 5 deg from 0, +2 and -2 deg.

The scenario and its overrides are set in one place, :data:`SCENARIO` and
:data:`OVERRIDES`; when a registered scenario carries the authors' world (velocity reset,
5 N m), set ``SCENARIO`` to it and empty ``OVERRIDES`` (the torque limit is still varied per
measurement). ``make cross-check-ode`` runs both sides::

    .venv/bin/python -m replication.crosscheck --ode build/cross-check-ode/ode.json \\
        --out-dir build/cross-check-ode

What the two engines say (README, "Other targets"): the saturated quanta agree (medians
within 0.1 % at +-10 and +-200 m/s, 0.8 % at -10 m/s with 5 N m) and equal the analytic
free-floating value (:func:`analytic`); MuJoCo's mean for v > 0 is 5 % larger, because its
stiffer floor catches the descending axle every few steps with a kick 25-45 % larger than the
quantum, where ODE's soft floor lets the wheels sink. The gravity-only drift differs by
28 % (ODE rolls rigidly, MuJoCo's friction does not build up in a step from rest); the
free-fall times agree to 2 steps in ~100.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from pathlib import Path

import mujoco
import numpy as np

from replication import env
from replication.world import model

#: The scenario the MuJoCo side starts from, and the overrides that make it the authors'
#: world apart from the velocity reset (which :func:`step` does by hand): commands take
#: effect at once, start upright. Switch here (only here) to a registered ``gazebo``
#: scenario once it exists.
SCENARIO = "paper"
OVERRIDES: dict = {"torque_limit": 5.0, "command_hold": 0.0, "init_tilt": 0.0}

#: The protocol both engines follow (``tools/ode_crosscheck.py`` has the same numbers).
PROTOCOL = {
    "quantum_steps": 25,  # steps per quantum run
    "quantum_skip": 5,  # first steps, left out of the steady value
    "commands": (10.0, -10.0, 200.0, -200.0),  # m/s, both wheels at v / r
    "torques": (5.0, 10.0),  # N m: the plugin's default wheelTorque, the URDF's <torque>
    "tilts": (0.0, 2.0, -2.0),  # deg, fall starts
    "fall_limit_deg": 5.0,
    "fall_cap": 3000,
    "fall_torque": 5.0,
}

#: Servo gain of the diagnostic row (:func:`gravity_with_gain`): large enough that the
#: damper servo holds the wheels almost rigidly within one step, as ODE's motor constraint
#: does, small enough for ``implicitfast`` (stable to about 3 unsaturated; see ``model``).
STIFF_SERVO_GAIN = 2.0


def make_env(
    torque_limit: float, velocity_reset: bool = True, **overrides
) -> env.BalanceEnvironment:
    """The project's environment for the cross-check at a wheel torque limit: one physics
    step per iteration, commands acting at once, with or without the velocity reset."""
    fields = {
        **OVERRIDES,
        "torque_limit": torque_limit,
        "velocity_reset": velocity_reset,
        **overrides,
    }
    return env.load(SCENARIO, seed=0, **fields)


def start(e: env.BalanceEnvironment, tilt_deg: float = 0.0) -> None:
    """At rest on the wheels at ``tilt_deg`` (``Physics.set_pitch``), servo targets 0."""
    e.reset_reading()
    e.physics.set_pitch(tilt_deg)
    e.physics.after_reset()


def _quat_y(e: env.BalanceEnvironment) -> float:
    return float(e.physics.orientation()[2])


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
    e: env.BalanceEnvironment,
    v: float,
    steps: int = PROTOCOL["quantum_steps"],
    skip: int = PROTOCOL["quantum_skip"],
) -> dict:
    """Per-step change of the chassis quaternion y with the velocity reset, command v."""
    start(e, 0.0)
    qy = [_quat_y(e)]
    for _ in range(steps):
        e.advance(v)
        qy.append(_quat_y(e))
    dq = np.diff(qy)
    return {**_stats(dq[skip:]), "first": [float(x) for x in dq[:skip]]}


def fall_steps(
    e: env.BalanceEnvironment,
    tilt: float,
    limit: float = PROTOCOL["fall_limit_deg"],
    cap: int = PROTOCOL["fall_cap"],
) -> int:
    """Free dynamics, target 0: steps until |true pitch| > ``limit`` (``cap`` if never)."""
    start(e, tilt)
    for n in range(1, cap + 1):
        e.advance(0.0)
        if abs(e.physics.pitch()) > limit:
            return n
    return cap


def gravity_with_gain(gain: float = STIFF_SERVO_GAIN) -> dict:
    """Diagnostic: the gravity quantum with a stiffer servo (see :data:`STIFF_SERVO_GAIN`)."""
    return quantum(make_env(5.0, servo_gain=gain), 0.0)


def measure(quick: bool = False) -> dict:
    """Every MuJoCo measurement (``quick``: the saturated quanta at 5 N m and gravity)."""
    t0 = time.perf_counter()
    torques = (5.0,) if quick else PROTOCOL["torques"]
    quanta, gravity = {}, {}
    for fmax in torques:
        e = make_env(fmax)
        for v in PROTOCOL["commands"]:
            quanta[f"{fmax:g}/{v:+g}"] = {"fmax": fmax, "v": v, **quantum(e, v)}
        gravity[f"{fmax:g}"] = {"fmax": fmax, **quantum(e, 0.0)}
    falls = {}
    if not quick:
        e = make_env(PROTOCOL["fall_torque"], velocity_reset=False)
        falls = {f"{t:+g}": fall_steps(e, t) for t in PROTOCOL["tilts"]}
    e = make_env(5.0)
    sc = e.scenario
    return {
        "engine": "MuJoCo",
        "mujoco": mujoco.__version__,
        "scenario": sc.name,
        "settings": {
            "dt": float(e.physics.model.opt.timestep),
            "integrator": model.ModelParams().integrator,
            "servo_gain": sc.servo_gain,
            "gravity": -float(e.physics.model.opt.gravity[2]),
            "rest_sink_m": e.physics.rest_sink(),
        },
        "quantum": quanta,
        "gravity": gravity,
        "gravity_stiff_servo": None
        if quick
        else {"servo_gain": STIFF_SERVO_GAIN, **gravity_with_gain()},
        "fall": falls,
        "fall_fmax": PROTOCOL["fall_torque"],
        "protocol": {k: PROTOCOL[k] for k in ("quantum_steps", "quantum_skip", "fall_limit_deg")},
        "seconds": time.perf_counter() - t0,
    }


# --- analytic references ---------------------------------------------------------------------
def analytic(fmax: float = 5.0, g: float = 9.81, dt: float = model.PHYSICS_DT) -> dict:
    """Two limits, from the URDF numbers alone, for the upright robot starting at rest.

    * ``saturated``: both motors at ``fmax`` and no ground force (the wheels spin freely on
      their hinges): the chassis frame, carrying the wheel masses, turns by
      ``-2 fmax dt^2 / I_frame`` per step, with ``I_frame`` its pitch inertia about the
      robot's centre of mass (the wheels' spin inertia is not in it); ``q_y`` moves by half
      that (``q_y = sin(theta / 2)``).
    * ``rolling``: gravity alone with the wheels locked to the chassis and rolling without
      slip: the robot turns about the contact point under the wheels, by
      ``M g a dt^2 / I_contact`` per step (``a``: centre of mass ahead of the axle).

    ODE's hard friction and motor rows reach ``rolling`` within one step from rest (its
    normal contact is soft, its friction is not: slip 0, CFM 0). MuJoCo's soft contact
    builds friction up with slip over several steps (``tests/test_physics.py``: the upright
    pitch acceleration relaxes from 16.6 to the rolling 11.7 rad/s^2 in ~10 ms), so in a
    world that zeroes the velocities before every step it never gets there: its gravity
    quantum (8.1e-6) lies between ``rolling`` (5.85e-6) and its own value on a frictionless
    floor (condim 1 on wheels and floor: 8.5e-6).
    """
    chassis = np.array([model.CHASSIS_COM_X_URDF, 0.0])  # (x, z) in the chassis frame
    wheels = [
        np.array([p[0], p[2] - model.CHASSIS_ABOVE_FOOTPRINT])
        for p in (model.LEFT_WHEEL_POS, model.RIGHT_WHEEL_POS)
    ]
    mc, mw = model.CHASSIS_MASS, model.WHEEL_MASS
    total = mc + 2 * mw
    com = (mc * chassis + mw * (wheels[0] + wheels[1])) / total
    iyy_c, iyy_w = model.CHASSIS_INERTIA[1], model.WHEEL_INERTIA[1]
    i_frame = iyy_c + mc * np.sum((chassis - com) ** 2)
    i_frame += sum(mw * np.sum((w - com) ** 2) for w in wheels)
    axle = 0.5 * (wheels[0] + wheels[1])
    contact = axle - np.array([0.0, model.WHEEL_RADIUS])
    i_contact = iyy_c + mc * np.sum((chassis - contact) ** 2)
    i_contact += sum(iyy_w + mw * np.sum((w - contact) ** 2) for w in wheels)
    torque = total * g * (com[0] - contact[0])
    return {
        "fmax": fmax,
        "g": g,
        "i_frame": float(i_frame),
        "i_contact": float(i_contact),
        "saturated_quantum": float(-0.5 * 2 * fmax * dt**2 / i_frame),
        "rolling_gravity_quantum": float(0.5 * torque * dt**2 / i_contact),
    }


# --- the comparison ------------------------------------------------------------------------
def compare(ode: dict, mj: dict) -> list[dict]:
    """Rows ``measurement, unit, ode, mujoco, ratio`` (ratio = ODE / MuJoCo) for every
    measurement both sides have: per quantum its median (the quantum proper: the change most
    steps make), mean and standard deviation over the steady steps."""
    keys = ("quantum_steps", "quantum_skip", "fall_limit_deg")
    if any(ode["protocol"].get(k) != mj["protocol"].get(k) for k in keys):
        raise ValueError(f"protocols differ: ODE {ode['protocol']}, MuJoCo {mj['protocol']}")
    rows = []

    def add(name: str, a, b, unit: str) -> None:
        ratio = a / b if (a is not None and b not in (None, 0)) else math.nan
        rows.append({"measurement": name, "unit": unit, "ode": a, "mujoco": b, "ratio": ratio})

    for key, q in ode["quantum"].items():
        if key in mj["quantum"]:
            mq = mj["quantum"][key]
            name = f"quantum {q['fmax']:g} N m, v {q['v']:+g} m/s"
            add(f"{name}: median", q["median"], mq["median"], "q_y/step")
            add(f"{name}: mean", q["mean"], mq["mean"], "q_y/step")
            add(f"{name}: std", q["std"], mq["std"], "q_y/step")
    for key, g in ode["gravity"].items():
        if key in mj["gravity"]:
            add(
                f"gravity only, {g['fmax']:g} N m: median",
                g["median"],
                mj["gravity"][key]["median"],
                "q_y/step",
            )
    stiff = mj.get("gravity_stiff_servo")
    if stiff and "5" in ode["gravity"]:
        add(
            f"gravity only, MuJoCo servo kv {stiff['servo_gain']:g}: median",
            ode["gravity"]["5"]["median"],
            stiff["median"],
            "q_y/step",
        )
    for key, n in ode.get("fall", {}).items():
        if key in mj.get("fall", {}):
            add(f"free fall to 5 deg from {key} deg", n, mj["fall"][key], "steps")
    return rows


def _fmt(x, unit: str) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:d}" if unit == "steps" else f"{x:+.4e}"


def format_table(rows: list[dict]) -> str:
    """The comparison as an aligned text table."""
    head = ("measurement", "unit", "ODE", "MuJoCo", "ratio")
    body = [
        (
            r["measurement"],
            r["unit"],
            _fmt(r["ode"], r["unit"]),
            _fmt(r["mujoco"], r["unit"]),
            "-" if math.isnan(r["ratio"]) else f"{r['ratio']:.3f}",
        )
        for r in rows
    ]
    widths = [max(len(x[i]) for x in (head, *body)) for i in range(len(head))]
    line = "  ".join(f"{{:<{w}}}" if i < 2 else f"{{:>{w}}}" for i, w in enumerate(widths))
    out = [line.format(*head), line.format(*("-" * w for w in widths))]
    out += [line.format(*b) for b in body]
    return "\n".join(out)


def write(rows: list[dict], out_dir: Path) -> tuple[Path, Path]:
    """``comparison.json`` and ``comparison.csv`` in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    js, cs = out_dir / "comparison.json", out_dir / "comparison.csv"
    js.write_text(json.dumps(rows, indent=1) + "\n")
    with cs.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["measurement", "unit", "ode", "mujoco", "ratio"])
        w.writeheader()
        w.writerows(rows)
    return js, cs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="MuJoCo side of the ODE cross-check, and the table")
    p.add_argument("--ode", type=Path, required=True, help="JSON of tools/ode_crosscheck.py")
    p.add_argument("--out-dir", type=Path, help="write mujoco.json, comparison.json/.csv here")
    p.add_argument("--quick", action="store_true", help="only the saturated quanta at 5 N m")
    args = p.parse_args(argv)
    ode = json.loads(args.ode.read_text())
    mj = measure(quick=args.quick)
    rows = compare(ode, mj)
    print(
        f"ODE ({ode['libode'].split()[0]} 0.16, pyode) vs MuJoCo {mj['mujoco']} "
        f"(scenario {mj['scenario']}, velocity reset by hand)"
    )
    print(format_table(rows))
    for fmax in PROTOCOL["torques"]:
        a = analytic(fmax)
        print(
            f"analytic, {fmax:g} N m: free-floating saturated quantum {a['saturated_quantum']:+.4e}"
            f" (I_frame {a['i_frame']:.5f} kg m^2)"
        )
    for g in (9.8, 9.81):
        a = analytic(g=g)
        print(
            f"analytic, g {g}: rigid-rolling gravity quantum {a['rolling_gravity_quantum']:+.4e}"
            f" (I_contact {a['i_contact']:.5f} kg m^2)"
        )
    if args.out_dir:
        args.out_dir.mkdir(parents=True, exist_ok=True)
        mj["analytic"] = [analytic(f) for f in PROTOCOL["torques"]] + [analytic(g=9.8)]
        (args.out_dir / "mujoco.json").write_text(json.dumps(mj, indent=1) + "\n")
        js, cs = write(rows, args.out_dir)
        print(f"wrote {args.out_dir / 'mujoco.json'}, {js}, {cs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
