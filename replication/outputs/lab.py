"""``make lab``: JupyterLab on ``notebooks/`` with the project's settings.

``python -m replication.outputs.lab [--results] [jupyter lab options]`` (what ``make lab``
runs; ``make lab PORT=8899 RESULTS=1``)

* ``--results``: the lab opens on :data:`LAB_DIR`, a folder of two links, ``notebooks/``
  (the sources) and ``executed/`` (the pipeline's executed copies, with their outputs:
  ``results/notebooks/``, or under ``$REPLICATION_RESULTS``); without it, on the folder
  ``make lab`` names (``notebooks/``). A notebook run from the lab writes to a scratch
  results directory unless ``REPLICATION_RESULTS`` is set
  (:func:`replication.runs.progress.use_scratch_results`);

* run as root (as in a container), adds ``--allow-root`` (JupyterLab refuses root
  without it) and says so on stderr; never silently;
* writes the venv's JupyterLab ``overrides.json`` (the jupytext ``.py`` notebooks open as
  notebooks) only when its content differs, so an unchanged file keeps its mtime;
* starts ``jupyter lab`` with :data:`SERVER_OPTIONS`:

  - ``ServerApp.kernel_websocket_connection_class``: :class:`KernelWebsocketConnection`.
    jupyter_server's kernel websocket handler awaits the kernel's ``kernel_info`` reply
    before it completes the websocket handshake; a browser that closes the socket in that
    window (as a first page load can, while the new kernel starts) makes the handler's
    ``on_close`` drop its connection, and the handshake that follows reads the dropped connection's ``kernel_ws_protocol``: ``AttributeError: 'NoneType'
    object has no attribute 'kernel_ws_protocol'``, a logged 500 (jupyter_server issue
    1265, unfixed in the locked 2.21.2). The class ends such a request quietly instead.
  - ``MappingKernelManager.transport_encryption=auto``: the kernel manager provisions
    CurveZMQ keys for kernels whose kernelspec declares ``supported_encryption: curve``
    (ipykernel's do), so IPKernelApp no longer warns that the kernel runs over TCP without
    encryption. The pipeline's kernel manager does the same for papermill.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

from jupyter_server.services.kernels.connection.channels import ZMQChannelsWebsocketConnection
from tornado import web

from replication import paths

#: JupyterLab settings: the jupytext ``.py`` files open with the notebook viewer.
LAB_OVERRIDES = {
    "@jupyterlab/docmanager-extension:plugin": {
        "defaultViewers": {"python": "Jupytext Notebook"},
    }
}
#: The server options ``make lab`` (and the tests' server) pass to ``jupyter lab``.
SERVER_OPTIONS = (
    "--ServerApp.kernel_websocket_connection_class="
    "replication.outputs.lab.KernelWebsocketConnection",
    "--MappingKernelManager.transport_encryption=auto",
)


#: The folder ``--results`` opens: links to the sources and to the executed notebooks.
LAB_DIR = paths.REPO_ROOT / "build" / "lab"


def results_folder(folder: str | Path = LAB_DIR) -> Path:
    """Makes ``folder`` hold two links, ``notebooks`` (the sources) and ``executed`` (the
    executed notebooks of the results root), replacing older links; returns it. Says so
    on stderr when no executed notebook exists yet."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    executed = paths.executed_notebooks(create=False)
    for name, target in (("notebooks", paths.NOTEBOOKS), ("executed", executed)):
        link = folder / name
        if link.is_symlink():
            link.unlink()
        link.symlink_to(target, target_is_directory=True)
    if not any(executed.glob("*.ipynb")):
        print(
            f"no executed notebooks in {executed} yet: `make replicate` (or QUICK=1) writes them",
            file=sys.stderr,
        )
    return folder


def lab_options(options: list[str]) -> list[str]:
    """``options``, with ``--results`` replaced by ``--notebook-dir=<results_folder()>``
    (and any other ``--notebook-dir`` dropped)."""
    if "--results" not in options:
        return list(options)
    rest = [o for o in options if o != "--results" and not o.startswith("--notebook-dir")]
    return [*rest, f"--notebook-dir={results_folder()}"]


class KernelWebsocketConnection(ZMQChannelsWebsocketConnection):
    """jupyter_server's kernel websocket connection, which ends quietly when the browser
    closed the socket before the handshake (instead of the handler's 500)."""

    _closed_early = False

    async def prepare(self):
        """Waits for the kernel as the base class does; if the socket was closed meanwhile,
        finishes the request before the handshake (tornado logs a ``Finish`` at debug level
        only; the connection's ``disconnect`` has already released the kernel channels)."""
        await super().prepare()
        if self._closed_early:
            self.log.debug("kernel websocket %s closed before its handshake", self.kernel_id)
            raise web.Finish()

    def disconnect(self):
        """The base class's disconnect, remembered for :meth:`prepare`."""
        self._closed_early = True
        return super().disconnect()


def overrides_path(prefix: str | Path = sys.prefix) -> Path:
    """The JupyterLab settings overrides of the environment at ``prefix``."""
    return Path(prefix, "share", "jupyter", "lab", "settings", "overrides.json")


def write_overrides(path: str | Path | None = None) -> bool:
    """Writes :data:`LAB_OVERRIDES` to ``path`` unless it already holds exactly that JSON
    text; True if it wrote."""
    path = Path(path) if path is not None else overrides_path()
    text = json.dumps(LAB_OVERRIDES, indent=2) + "\n"
    try:
        if path.read_text() == text:
            return False
    except (FileNotFoundError, UnicodeDecodeError):
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return True


def lab_command(*options: str) -> list[str]:
    """The ``jupyter lab`` command line with :data:`SERVER_OPTIONS` and ``options``."""
    jupyter = shutil.which("jupyter", path=str(Path(sys.executable).parent)) or "jupyter"
    return [jupyter, "lab", *SERVER_OPTIONS, *options]


def root_options(options: list[str], euid: int | None = None) -> list[str]:
    """``options`` plus ``--allow-root`` when running as root (``euid`` 0), with a line on
    stderr saying so; unchanged otherwise, or when the option is there already."""
    euid = os.geteuid() if euid is None else euid
    if euid != 0 or "--allow-root" in options:
        return list(options)
    print(
        "running as root: passing --allow-root to jupyter lab (it refuses root without it); "
        "run as another user to avoid it",
        file=sys.stderr,
    )
    return [*options, "--allow-root"]


def main(argv: list[str] | None = None) -> None:
    """Writes the overrides if needed, then replaces this process by ``jupyter lab``."""
    options = root_options(lab_options(sys.argv[1:] if argv is None else list(argv)))
    if write_overrides():
        print(f"wrote {overrides_path()}")
    command = lab_command(*options)
    os.execv(command[0], command)


if __name__ == "__main__":
    main()
