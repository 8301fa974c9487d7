"""The engine cross-check: MuJoCo against ODE (``tools/ode_crosscheck.py``) in the authors'
velocity-reset world, and MuJoCo against the analytic limits it should meet without ODE.

The ODE test needs Debian's ``python3-pyode`` under ``/usr/bin/python3`` (``make
cross-check-ode`` installs it); without it that test is skipped, with the reason.
"""

import json
import math
import subprocess
from pathlib import Path

import pytest

from replication import crosscheck

ROOT = Path(__file__).resolve().parent.parent
SYSTEM_PYTHON = "/usr/bin/python3"
ODE_SCRIPT = ROOT / "tools" / "ode_crosscheck.py"


def _has_pyode() -> bool:
    try:
        done = subprocess.run(
            [SYSTEM_PYTHON, "-c", "import ode, numpy"], capture_output=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


HAS_PYODE = _has_pyode()


@pytest.fixture(scope="module")
def mujoco_quick():
    return crosscheck.measure(quick=True)


@pytest.mark.skipif(
    not HAS_PYODE,
    reason=f"needs Debian's python3-pyode and python3-numpy under {SYSTEM_PYTHON} "
    "(`make cross-check-ode` installs them)",
)
def test_ode_and_mujoco_saturated_quanta_agree_at_5_nm(tmp_path, mujoco_quick):
    """Saturated wheels at 5 N m, velocity reset: the per-step q_y quantum (median of
    steps 6-25) of ODE and MuJoCo agree within 5 % for v = +-10 and +-200 m/s."""
    out = tmp_path / "ode.json"
    done = subprocess.run(
        [SYSTEM_PYTHON, str(ODE_SCRIPT), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    ode = json.loads(out.read_text())
    assert ode["settings"]["quickstep_iterations"] == 50
    assert ode["settings"]["sor_w"] == pytest.approx(1.3)
    rows = crosscheck.compare(ode, mujoco_quick)  # also checks the protocols match
    assert rows
    for v in crosscheck.PROTOCOL["commands"]:
        a, b = ode["quantum"][f"5/{v:+g}"], mujoco_quick["quantum"][f"5/{v:+g}"]
        assert (
            math.copysign(1.0, a["median"])
            == math.copysign(1.0, b["median"])
            == -math.copysign(1.0, v)
        )
        assert a["median"] == pytest.approx(b["median"], rel=0.05), v
    # The gravity-only drift: ODE rolls rigidly (the analytic value at Gazebo's g 9.8).
    rolling = crosscheck.analytic(5.0, g=ode["settings"]["gravity"])["rolling_gravity_quantum"]
    assert ode["gravity"]["5"]["median"] == pytest.approx(rolling, rel=0.01)


def test_mujoco_saturated_quantum_is_the_free_floating_one(mujoco_quick):
    """With the axle lifting off (v < 0) the robot floats: the quantum is -2 fmax dt^2 /
    I_frame / 2 in q_y, from the URDF numbers alone."""
    free = crosscheck.analytic(5.0)["saturated_quantum"]
    for v in (-10.0, -200.0):
        q = mujoco_quick["quantum"][f"5/{v:+g}"]
        assert q["median"] == pytest.approx(-free, rel=0.002)
        assert q["std"] < 1e-3 * abs(free)
    # v > 0 presses the axle into the floor: most steps still make the free quantum.
    assert mujoco_quick["quantum"]["5/+10"]["median"] == pytest.approx(free, rel=0.002)


def test_comparison_table_and_files(tmp_path, mujoco_quick):
    fake_ode = json.loads(json.dumps(mujoco_quick))  # same schema, ratio 1 everywhere
    fake_ode["libode"] = "ODE test"
    rows = crosscheck.compare(fake_ode, mujoco_quick)
    assert all(r["ratio"] == pytest.approx(1.0) for r in rows)
    table = crosscheck.format_table(rows)
    assert table.splitlines()[0].split() == ["measurement", "unit", "ODE", "MuJoCo", "ratio"]
    js, cs = crosscheck.write(rows, tmp_path)
    assert json.loads(js.read_text()) == json.loads(json.dumps(rows))
    assert cs.read_text().splitlines()[0] == "measurement,unit,ode,mujoco,ratio"
    fake_ode["protocol"] = {**fake_ode["protocol"], "quantum_skip": 0}
    with pytest.raises(ValueError, match="protocols differ"):
        crosscheck.compare(fake_ode, mujoco_quick)


def test_make_env_applies_the_overrides_and_the_torque():
    sc = crosscheck.make_env(10.0).scenario
    assert sc.torque_limit == 10.0
    for field, value in crosscheck.OVERRIDES.items():
        if field != "torque_limit":
            assert getattr(sc, field) == value
