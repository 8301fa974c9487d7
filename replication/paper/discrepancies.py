"""Every paper-vs-code discrepancy, the choice each scenario makes, and the evidence for
the mechanisms of ``gazebo`` and the deviations of ``learnable`` -- computed from data,
so no number in it can go stale.

:data:`DISCREPANCIES` lists each discrepancy between the paper and the authors' code
(``sezan92/self_balancing_robot`` @ dd9304f: the URDF, the controller nodes, the DQN
notebook; the Gazebo and plugin sources are cited in ``docs/sources.md``) and the field
that decides it; :func:`discrepancy_table` reads every scenario's choice from
:data:`replication.world.scenarios.REGISTRY` and the agents' defaults from their configs.
:func:`deviation_evidence` states what each mechanism of ``gazebo`` (and each field in
which ``learnable`` differs from ``paper``) does, from the ablation runs of notebook 05; :func:`timing_evidence` puts the
random-policy episode lengths of :func:`replication.evidence.timing_table` beside the
authors' log.
"""

from __future__ import annotations

import dataclasses

import pandas as pd

from replication import controllers, evidence
from replication.agents import DQNConfig, QLearningConfig
from replication.analysis.display import fmt, summarise
from replication.world import scenarios

#: Every paper-vs-code discrepancy, and the field that decides it (``scenario.<field>``,
#: ``agent.<field>`` or ``<module>.<NAME>``); sources in ``docs/sources.md``.
DISCREPANCIES: tuple[dict[str, str], ...] = (
    {
        "item": "pitch the agents read",
        "paper": "pitch angle (true pitch, degrees)",
        "code": "imu.orientation.y * 180/3.14 (≈ half the pitch)",
        "field": "scenario.pitch_reading",
    },
    {
        "item": "episode limit",
        "paper": "±5°",
        "code": "0.085 * 180/3.14 quat-y 'degrees' (9.75° true)",
        "field": "scenario.pitch_limit",
    },
    {
        "item": "length of one iteration",
        "paper": "not stated (ROS service latency)",
        "code": "≈ 1.7 physics steps, varying 0-5 (the pre-fill trace); the first reading of this "
        "project took 1 step from the random-policy lengths alone",
        "field": "scenario.control_period",
    },
    {
        "item": "command update",
        "paper": "not stated",
        "code": "diff-drive plugin updateRate 10 Hz (0.1 s hold)",
        "field": "scenario.command_hold",
    },
    {
        "item": "chassis centre of mass",
        "paper": "not stated",
        "code": "URDF +0.0375 m (box front face)",
        "field": "scenario.com_x",
    },
    {
        "item": "wheel torque",
        "paper": "not stated",
        "code": "URDF <torque>10</torque>, a name the ROS 1 diff-drive plugin does not read; it "
        "reads wheelTorque, default 5 N·m (gazebo_ros_diff_drive.cpp, kinetic-devel)",
        "field": "scenario.torque_limit",
    },
    {
        "item": "a second drive plugin",
        "paper": "not mentioned",
        "code": "robot3.urdf.xacro loads gazebo_ros_planar_move on cmd_vel2 (never published): "
        "every link's velocity set to zero before every physics step",
        "field": "scenario.velocity_reset",
    },
    {
        "item": "the diff-drive plugin's reset",
        "paper": "not mentioned",
        "code": "Reset() clears the stored command but not the joints' velocity targets, and "
        "Gazebo's world reset leaves the ODE motors' targets and fmax as they were "
        "(World::Reset -> ODEJoint::Reset: dJointReset clears only the solver's lambdas); the "
        "first update after a reset comes after 0.1 s",
        "field": "scenario.targets_survive_reset",
    },
    {
        "item": "the training loop's order",
        "paper": "choose, unpause, publish, read, pause (Algorithm 2)",
        "code": "cell 28: unpause, publish, read at once, pause, ..., unpause: the steps between "
        "two readings run under the previous command (the pre-fill, cell 22, publishes first)",
        "field": "scenario.publish_after_steps",
    },
    {
        "item": "the network's prediction",
        "paper": "not mentioned",
        "code": "cell 28 calls model.predict with physics running (after the previous "
        "iteration's unpause): a greedy iteration lasts longer by its latency, not recorded",
        "field": "scenario.network_steps_per_iteration",
    },
    {
        "item": "physics steps per iteration",
        "paper": "not stated",
        "code": "0-5, about 1.7 on average, set by the unpause/pause service latency (counted "
        "from the pre-fill trace)",
        "field": "scenario.steps_per_iteration",
    },
    {
        "item": "reset with physics paused",
        "paper": "reset, wait 1 s, read",
        "code": "every episode ends paused, so the reset, the wait and the first reading see no "
        "physics step: the first reading is the previous episode's last (zero-reward episodes "
        "after failures)",
        "field": "scenario.stale_first_reading",
    },
    {
        "item": "reset with physics running",
        "paper": "reset, wait 1 s, read",
        "code": "before the pre-fill and the first training episode the 1 s wait runs physics "
        "(the previous segment ended unpaused): the old targets act until the first update",
        "field": "scenario.reset_wait",
    },
    {
        "item": "initial state",
        "paper": "reset, wait 1 s",
        "code": "Gazebo reset to the spawn pose (upright, z = 0: the wheels start 11 cm below "
        "the floor and are pushed out, not modelled here); the 1 s wait ran with physics "
        "paused except before the pre-fill and the first episode",
        "field": "scenario.init_tilt",
    },
    {
        "item": "iterations per episode / maximum reward",
        "paper": "2000 iterations; Q-learning maximum written 200",
        "code": "2000",
        "field": "scenario.max_iterations",
    },
    {
        "item": "Q-learning update",
        "paper": "Q ← Q + α(r + γ max Q′) (Eq. 1, no −Q)",
        "code": "— (not published)",
        "field": "agent.update_rule",
    },
    {
        "item": "DQN target",
        "paper": "Q_pred ← r, or r + γ max Q(s′)",
        "code": "Q[a] ← Q[a] + α·r, or Q[a] + α(r + γ max Q(s′)); no target network",
        "field": "agent.target_rule",
    },
    {
        "item": "DQN loss / optimiser",
        "paper": "'abs' loss",
        "code": "mean absolute error, Adam lr 0.01",
        "field": "agent.loss",
    },
    {
        "item": "degrees per radian",
        "paper": "—",
        "code": "180/3.1416 in the PID, fuzzy and LQR nodes; 180/3.14 in the DQN notebook",
        "field": "controllers.CONTROLLER_SCALE",
    },
    {
        "item": "exploration",
        "paper": "ε-greedy, ε not given",
        "code": "ε from 1, × 0.999 per random action",
        "field": "agent.exploration",
    },
    {
        "item": "replay / training",
        "paper": "random minibatch at the end of every episode",
        "code": "deque 1000, one fit of 100 per episode",
        "field": "agent.memory",
    },
    {
        "item": "the pre-fill",
        "paper": "experience replay",
        "code": "cell 22: 1000 random steps that store the raw quaternion y and compare it with "
        "the scaled limit: every reward +1, no reset (the printed memory: all rewards 1)",
        "field": "agent.prefill_mode",
    },
    {
        "item": "action units",
        "paper": "±10 … ±200 m/s",
        "code": "cmd_vel.linear.x = v (m/s)",
        "field": "agent.actions",
    },
)


#: The modules whose constants a discrepancy can name (``<module>.<NAME>``).
_MODULES = {"controllers": controllers}


def _agent_default(name: str) -> str:
    values = []
    for label, cfg in (("Q-learning", QLearningConfig()), ("DQN", DQNConfig())):
        if hasattr(cfg, name):
            v = getattr(cfg, name)
            if dataclasses.is_dataclass(v):
                v = getattr(v, "schedule", v)
            values.append(f"{label}: {summarise(v) if isinstance(v, tuple) else fmt(v)}")
    return "; ".join(values) or "—"


def discrepancy_table() -> pd.DataFrame:
    """Each discrepancy, what decides it, and the choice of every registered scenario.

    Scenario fields are read from :data:`replication.world.scenarios.REGISTRY` (one column per
    scenario); agent fields do not depend on the scenario and show the agents' default
    configs (column ``default in code``), which every sweep uses unless a field is given;
    other fields (``module.NAME``) show that constant of ``replication.<module>``.
    """
    rows = []
    for d in DISCREPANCIES:
        where, name = d["field"].split(".", 1)
        row = {
            "item": d["item"],
            "paper says": d["paper"],
            "code says": d["code"],
            "decided by": d["field"],
        }
        for sc_name, sc in scenarios.REGISTRY.items():
            row[f"`{sc_name}`"] = fmt(getattr(sc, name)) if where == "scenario" else "·"
        if where == "agent":
            row["default in code"] = _agent_default(name)
        elif where == "scenario":
            row["default in code"] = "·"
        else:
            row["default in code"] = f"{where}.{name} = {fmt(getattr(_MODULES[where], name))}"
        rows.append(row)
    return pd.DataFrame(rows)


def deviation_evidence(ablation: pd.DataFrame | None, base: str = "learnable") -> pd.DataFrame:
    """Per mechanism of ``base`` (:data:`replication.world.scenarios.ABLATIONS`) and per learner:
    how the runs fare with it (``base``) and with it undone (the ablation variant).

    Args:
        ablation: :func:`replication.analysis.measures.run_summary` of the ablation's
            runs (``variant`` and ``learner`` columns; notebook 05's).

    Returns:
        One row per (mechanism, learner): the fields' values with it and undone, and for
        each variant the seeds that reached the cap, of how many, and the median first
        full episode.
    """
    start = scenarios.get(base)
    rows = []
    have = ablation is not None and len(ablation) and "variant" in ablation
    for label, over in scenarios.ABLATIONS[base].items():
        undone = f"{base}, {label}"
        for learner in dict.fromkeys(ablation["learner"]) if have else []:
            row = {
                "mechanism undone": label,
                "learner": learner,
                "fields": ", ".join(over),
                "with it": ", ".join(fmt(getattr(start, f)) for f in over),
                "undone": ", ".join(fmt(v) for v in over.values()),
            }
            for name, variant in (("with it", base), ("undone", undone)):
                sel = ablation[(ablation["variant"] == variant) & (ablation["learner"] == learner)]
                row[f"{name}: reached the cap"] = (
                    f"{int(sel['reached_cap'].sum())}/{int(sel['seeds'].sum())}"
                    if len(sel)
                    else "—"
                )
                row[f"{name}: first full (median)"] = (
                    sel["first_full_median"].iloc[0] if len(sel) else float("nan")
                )
            rows.append(row)
    return pd.DataFrame(rows)


def timing_evidence(timing: pd.DataFrame) -> pd.DataFrame:
    """:func:`replication.evidence.timing_table` as the report shows it, beside the
    lengths of the random early episodes of the authors' DQN log."""
    lo, hi = evidence.AUTHORS_RANDOM_EPISODES
    shown = timing.rename(columns={"median_in_authors_range": f"median in the authors' {lo}-{hi}"})
    return shown.drop(columns=["max"], errors="ignore")
