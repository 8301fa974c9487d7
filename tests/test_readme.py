"""The README's Python snippets, each run as a script, as a reader would paste it.

Each ```python block of README.md is saved as a file and run with ``python file.py`` --
no ``if __name__ == "__main__":`` guard, as snippets have none -- in a scratch directory
with a scratch ``REPLICATION_RESULTS`` (where tiny agents are shipped first, under the
names the README loads, for a snippet that loads the agents that ship). The sweep snippet starts a process pool: its
workers must not run the script again (it hung: the workers re-ran the sweep and waited
for the parent's runs). The snippets are kept small (a few seconds of training) for it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"


#: Ships tiny agents under the names the README loads, as notebooks 02 and 03 do
#: (``replication.runs.trained.save_trained`` of a finished run).
SHIP = """
from replication.runs import spec, sweep, trained
for name, kind, fields in (("dqn-2x40", "dqn", {"hidden": (40, 40), "prefill": 50}),
                           ("qlearning-a0.7", "qlearning", {"alpha": 0.7})):
    s = spec.RunSpec.make(kind, "gazebo", 3, 0, {"max_iterations": 100}, **fields)
    sweep.run_sweep([s], progress=False)
    trained.save_trained(name, s)
"""


def snippets() -> list[str]:
    """The README's ```python blocks, in order."""
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), re.M | re.S)


def test_the_readme_has_python_snippets():
    blocks = snippets()
    assert len(blocks) >= 3
    assert any("sweep.run_sweep" in b for b in blocks)


@pytest.mark.parametrize("index", range(len(snippets())))
def test_a_readme_snippet_runs_as_a_script(tmp_path, index):
    script = tmp_path / f"snippet_{index}.py"
    script.write_text(snippets()[index])
    env = dict(os.environ, REPLICATION_RESULTS=str(tmp_path / "results"), REPLICATION_WORKERS="2")
    if "load_trained" in snippets()[index]:  # agents shipped as make replicate ships them
        subprocess.run([sys.executable, "-c", SHIP], cwd=tmp_path, env=env, check=True, timeout=600)
    proc = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "another process is computing" not in proc.stdout
    if "run_sweep" in script.read_text():  # the workers did not run the script again
        assert proc.stdout.count("sweep: 9 runs") == 1, proc.stdout
        assert len(list((tmp_path / "results" / "runs").glob("[0-9a-f]" * 12))) == 9
