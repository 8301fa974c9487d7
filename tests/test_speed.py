"""The bare physics (replication.speed): a recorded training's physics, replayed by the
compiled loop, is that training's physics bit for bit, and nothing more."""

from __future__ import annotations

import numpy as np
import pytest

from replication import env, speed, train
from replication.agents import make_config
from replication.world.state import STATE_SPEC


@pytest.mark.parametrize("scenario", ["learnable", "gazebo", "paper"])
def test_the_replay_ends_each_episode_where_training_did(scenario):
    rec = speed.learner_recording(scenario, 4000)
    assert len(rec.starts) >= 3 and rec.steps > 1000
    assert rec.offsets[0] == 0 and rec.offsets[-1] == rec.steps
    e = env.load(scenario, seed=0)
    for i in range(len(rec.starts)):
        one = speed.Recording(
            rec.scenario,
            rec.starts[i : i + 1],
            np.array([0, rec.offsets[i + 1] - rec.offsets[i]]),
            rec.trace[rec.offsets[i] : rec.offsets[i + 1]],
            rec.ends[i : i + 1],
        )
        _, qpos = speed.replay(one, e)
        assert np.array_equal(qpos, rec.ends[i]), i


def test_without_the_velocity_reset_the_replay_is_other_physics():
    rec = speed.learner_recording("gazebo", 3000)
    i = int(np.argmax(np.diff(rec.offsets)))  # the longest episode
    one = speed.Recording(
        rec.scenario,
        rec.starts[i : i + 1],
        np.array([0, rec.offsets[i + 1] - rec.offsets[i]]),
        rec.trace[rec.offsets[i] : rec.offsets[i + 1]],
        rec.ends[i : i + 1],
    )
    assert np.array_equal(speed.replay(one)[1], rec.ends[i])
    e = env.load("gazebo", seed=0, velocity_reset=False, servo_gain=10.0)
    assert not np.array_equal(speed.replay(one, e)[1], rec.ends[i])


def test_every_physics_step_of_a_training_run_is_recorded():
    # a DQN run in the Gazebo world (drawn steps, a reset's stale reading) and one with
    # per-step updates: the recording holds exactly the steps the run's episodes took (a
    # running reset's wait is the reset's, not recorded: none here)
    for fields in (
        {"hidden": (8, 8), "prefill": 50},
        {"hidden": (8, 8), "prefill": 50, "updates_per_step": 1, "batch": 20},
    ):
        sc = env.get("gazebo", max_iterations=60, reset_wait=0.0)
        run = train.Run(make_config("dqn", **fields), sc, 6, 2)
        result = train.run_batch([run], record=10**6)[0]
        rec = speed.Recording(run.scenario, *result.physics_record)
        assert rec.steps == result.physics_steps
        _, qpos = speed.replay(rec)
        assert np.array_equal(qpos, rec.ends[-1])
    assert int(STATE_SPEC) > 0


def test_bare_step_time_is_per_step_and_in_microseconds():
    """A units check, not a speed claim: one MuJoCo step of this model cannot take 0.1 µs
    (per-call cost alone is more) nor 1 ms (that would be seconds, or the total)."""
    b = speed.bare_step_us("learnable", steps=3000, rounds=1)
    assert 0.1 < b < 1000.0
