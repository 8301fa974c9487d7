"""Shipping a finished run's agent: its state copied from the run store into
``results/trained/<name>/seed-<n>/`` (:mod:`replication.learners.trained` reads it back).

The notebooks call :func:`save_trained` after their sweeps for the headline runs::

    for spec in specs:
        trained.save_trained(f"qlearning-a{spec.agent.alpha:g}", spec)
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from replication.learners.trained import write_trained
from replication.runs import store
from replication.runs.code_version import CODE_VERSION
from replication.runs.spec import RunSpec
from replication.validation import SweepError


def save_trained(
    name: str, spec: RunSpec, root: str | Path | None = None, runs: str | Path | None = None
) -> Path:
    """Copies the final agent state of a finished run into the trained agents; returns
    the agent's directory.

    The state file's bytes are the run store's, checked against the store's checksum;
    ``config.json`` records the agent config, the scenario name and overrides, the
    episodes, the seed, the run key and code version, and the state's SHA-256.

    Args:
        name: the agent's name, e.g. ``qlearning-a0.7`` or ``dqn-2x40``.
        spec: the finished run.
        root: the trained agents' directory (default ``results/trained``).
        runs: the run store (default ``results/runs``).

    Raises:
        SweepError: the run is not in the store, or failed its check.
        TrainedAgentError: a name that cannot be a directory name.
    """
    store.load_state(spec, runs)  # the run is there and every file matches its checksum
    d = store.run_dir(spec, runs)
    state_file = store.state_file(spec)
    data = (d / state_file).read_bytes()
    meta = json.loads((d / store.COMPLETE_MARKER).read_bytes())
    if hashlib.sha256(data).hexdigest() != meta["files"][state_file]["sha256"]:
        raise SweepError(f"run {spec.label} [{spec.key}]: {state_file} changed while read")
    record = {
        "scenario": spec.scenario_name,
        "overrides": spec.to_dict()["overrides"],
        "episodes": int(spec.episodes),
        "seed": int(spec.seed),
        "run_key": spec.key,
        "code_version": CODE_VERSION,
    }
    return write_trained(name, spec.agent, data, record, root)
