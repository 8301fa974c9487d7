"""The authors' own printed output, as data: the pre-fill replay memory and the episode log.

Both come from ``Notebook/SelfBalanceDeepRLQ.ipynb`` of the authors' public code
(:data:`SOURCE` names the repository, commit and cells; ``tools/extract_authors_output.py``
copied the outputs verbatim into ``replication/assets/authors/``). They are the only
record of what the authors' simulation did, and :mod:`replication.evidence` measures a
scenario's simulated output against them.

* :func:`prefill` -- the 1000 transitions ``(s, r, a, s')`` the notebook's cell 22 stored
  with random actions before training. Because of a scaling bug (the loop compares the
  raw quaternion y with the *scaled* limit ``0.085 * 180/3.14``) the robot was never
  reset and every state after the first is the raw ``imu.orientation.y``: a 1000-iteration
  random walk of one uninterrupted simulation.
* :func:`episode_log` -- one row per training episode. The loop prints nothing for an
  episode whose accumulated reward is 0 (it ended at its first iteration), so the
  episodes missing from the printed log are exactly the zero-reward ones.

What the printed numbers mean (cell 28's loop): ``rAll`` counts 1 for every iteration and
keeps counting on the iteration that leaves the limit (``r`` keeps its last value), so a
printed "Failed! Reward R" is an episode of ``R`` iterations; a zero-reward episode ran
one iteration; "Passed! Reward 2000" ran the full 2000.
"""

from __future__ import annotations

import ast
import functools
import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

ASSETS = Path(__file__).resolve().parent / "assets" / "authors"
#: Repository, commit, notebook and cells the outputs were copied from.
SOURCE: dict = json.loads((ASSETS / "source.json").read_text())
#: The notebook's reading scale, ``scale = 180/3.14`` (cell 17).
NOTEBOOK_SCALE = 180.0 / 3.14
#: The notebook's iteration cap, ``iters = 2000`` (cell 19).
NOTEBOOK_ITERATIONS = 2000
#: The notebook's episodes, ``num_episodes = 1500`` (cell 15).
NOTEBOOK_EPISODES = 1500

_LOG_LINE = re.compile(r"^Episode (\d+) (Failed|Passed)! Reward (\d+)( after full episode)?$")


class AuthorsDataError(ValueError):
    """The committed copy of the authors' output is not what its parser expects."""


def _text(name: str) -> str:
    return (ASSETS / name).read_text()


@functools.cache
def prefill() -> pd.DataFrame:
    """The pre-fill replay memory, in the order stored (oldest first).

    Returns:
        Columns ``s``, ``reward``, ``action``, ``s_next`` exactly as printed, and
        ``qy``, ``qy_next``: the same states as the raw quaternion y. The first stored
        state is the only scaled one (read before the loop as ``y * 180/3.14``); every
        other state is raw because of the bug described in the module docstring.
    """
    text = _text("prefill_memory.txt").strip()
    if not (text.startswith("deque(") and text.endswith(")")):
        raise AuthorsDataError("prefill_memory.txt is not the printed repr of a deque")
    rows = ast.literal_eval(text[len("deque(") : -1])  # literals only: no code is run
    if not all(isinstance(r, tuple) and len(r) == 4 for r in rows):
        raise AuthorsDataError("prefill_memory.txt: every entry must be (s, r, a, s')")
    df = pd.DataFrame(rows, columns=["s", "reward", "action", "s_next"])
    df["qy"] = df["s"].astype(float)
    df.loc[0, "qy"] = df.loc[0, "s"] / NOTEBOOK_SCALE
    df["qy_next"] = df["s_next"].astype(float)
    return df


@functools.cache
def episode_log() -> pd.DataFrame:
    """One row per training episode, the unprinted (zero-reward) ones included.

    Returns:
        Columns ``episode`` (0-based, as printed), ``status`` (``failed``, ``passed`` or
        ``zero``), ``reward`` (the printed ``rAll``, 0 for the unprinted), ``length``
        (iterations run: ``rAll``, 2000, or 1 for a zero-reward episode) and ``full``
        (reached the 2000-iteration cap).
    """
    printed: dict[int, tuple[str, int]] = {}
    for line in _text("episode_log.txt").splitlines():
        line = line.strip()
        if not line:
            continue
        m = _LOG_LINE.match(line)
        if m is None:
            raise AuthorsDataError(f"episode_log.txt: unexpected line {line!r}")
        episode, status, reward = int(m[1]), m[2].lower(), int(m[3])
        if episode in printed:
            raise AuthorsDataError(f"episode_log.txt: episode {episode} printed twice")
        printed[episode] = (status, reward)
    if max(printed) >= NOTEBOOK_EPISODES:
        raise AuthorsDataError("episode_log.txt: an episode beyond the notebook's 1500")
    status = [printed.get(i, ("zero", 0))[0] for i in range(NOTEBOOK_EPISODES)]
    reward = np.array([printed.get(i, ("zero", 0))[1] for i in range(NOTEBOOK_EPISODES)])
    df = pd.DataFrame({"episode": np.arange(NOTEBOOK_EPISODES), "status": status, "reward": reward})
    df["length"] = np.where(df["status"] == "zero", 1, df["reward"])
    df["full"] = df["status"] == "passed"
    return df
