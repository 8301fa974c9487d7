"""Regenerates environment.lock from pyproject.toml's loose requirements.

Run by `make lock`: installs the loose requirements into a throw-away venv with plain
pip and writes `pip freeze` with exact pins. torch is pinned to the CPU wheel on disk
(``torch==2.13.0``; the local ``+cpu`` tag is dropped so the pin reads as the
requirement does).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip"]
        subprocess.run([*pip, "install", "--quiet", *deps], check=True)
        frozen = subprocess.run(
            [*pip, "freeze", "--exclude-editable"], check=True, capture_output=True, text=True
        ).stdout
    lines = []
    for line in frozen.splitlines():
        if line.lower().startswith("torch=="):
            line = line.split("+", 1)[0]
        if "nvidia" in line.lower() or line.lower().startswith("triton"):
            raise SystemExit(f"refusing to lock a CUDA package: {line}")
        lines.append(line)
    header = "# Exact pins for `pip install -r environment.lock` (regenerate with `make lock`).\n"
    (ROOT / "environment.lock").write_text(header + "\n".join(lines) + "\n")
    print(f"wrote environment.lock with {len(lines)} pins")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
