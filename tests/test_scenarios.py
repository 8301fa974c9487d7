"""Scenario registry and validation: unknown names and bad values fail before simulation."""

import math

import pytest

from replication import env
from replication.world import scenarios
from replication.world.scenarios import ScenarioError


def test_registry_has_the_scenarios():
    assert set(scenarios.names()) == {
        "paper",
        "gazebo",
        "original-code",
        "learnable",
        "upright-com",
    }


def test_paper_defaults_are_the_papers():
    sc = scenarios.get("paper")
    assert sc.pitch_reading == "true"
    assert sc.pitch_limit == 5.0
    assert sc.max_iterations == 2000
    assert sc.torque_limit == 10.0
    assert sc.command_hold == pytest.approx(0.1)
    assert sc.physics_dt == pytest.approx(0.001)


def test_original_code_reads_quaternion_y_with_its_limit():
    sc = scenarios.get("original-code")
    assert sc.pitch_reading == "quat_y"
    assert sc.pitch_limit == pytest.approx(0.085 * 180 / 3.14)
    # In true pitch the code's limit is 2 asin(0.085) = 9.75 degrees, not 5.
    assert math.degrees(2 * math.asin(0.085)) == pytest.approx(9.75, abs=0.01)


def test_override_by_name_renames_and_validates():
    sc = scenarios.get("paper", control_period=10)
    assert sc.control_period == 10
    assert sc.name.startswith("paper+")
    assert scenarios.get("paper", control_period=1) == scenarios.get("paper")


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"control_period": -1}, "control_period"),
        ({"control_period": 0}, "control_period"),
        ({"init_tilt": float("nan")}, "init_tilt"),
        ({"pitch_limit": 0.0}, "pitch_limit"),
        ({"pitch_reading": "euler"}, "pitch_reading"),
        ({"max_iterations": 2.5}, "max_iterations"),
        ({"torque_limit": float("inf")}, "torque_limit"),
    ],
)
def test_bad_values_name_the_field_and_the_allowed_range(kwargs, field):
    with pytest.raises(ScenarioError, match=field) as info:
        env.load("paper", **kwargs)
    assert "allowed" in str(info.value)


def test_unknown_scenario_lists_the_registered_ones():
    with pytest.raises(ScenarioError, match="paper, gazebo, original-code, learnable"):
        env.load("no-such-scenario")


def test_unknown_override_lists_the_fields():
    with pytest.raises(ScenarioError, match="control_period") as info:
        env.load("paper", contrl_period=3)
    assert "contrl_period" in str(info.value)


def test_errors_come_before_any_compilation(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("compiled a model for a bad scenario")

    monkeypatch.setattr(env, "make_physics", boom)
    with pytest.raises(ScenarioError):
        env.load("paper", init_tilt=float("nan"))


def test_shipped_mjcf_is_the_generated_one():
    """``replication/assets/balance_robot.xml`` (for viewers) is ``robot_xml()`` (URDF values)."""
    from pathlib import Path

    from replication.world import model

    shipped = Path(model.__file__).parent.parent / "assets" / "balance_robot.xml"
    assert shipped.read_text() == model.robot_xml(), "regenerate: python -m replication.world.model"
