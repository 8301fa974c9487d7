"""What a sweep shows, and what a notebook run by hand does.

* Under ``make replicate`` a sweep draws a tqdm bar (``\\r`` frames, time left) when the
  pipeline's stderr is a terminal (a pty here), and prints plain ``k/N done`` lines, no
  ``\\r``, when it is a file; neither prints kernel-shutdown noise.
* The pipeline's kernel manager shuts a kernel down without the SIGINT jupyter_client sends
  first (the source of ``KeyboardInterrupt caught in kernel`` and ``--- Logging error ---``).
* A notebook run in a kernel by hand writes to the scratch results directory unless
  ``REPLICATION_RESULTS`` is set, and says where; a long sweep warns first.
"""

from __future__ import annotations

import asyncio
import os
import pty
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
from pathlib import Path

import pytest

from replication import paths, pipeline
from replication.runs import progress, spec, sweep

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable

#: A notebook with a sweep of three tiny runs, as the pipeline's notebooks are written.
TINY_NOTEBOOK = textwrap.dedent(
    """
    # ---
    # jupyter:
    #   kernelspec:
    #     display_name: replication (.venv)
    #     language: python
    #     name: replication
    # ---

    # %% tags=["parameters"]
    scenario: str = "learnable"  # scenario
    seeds: list = [0, 1, 2]  # seeds
    episodes: int = 2  # episodes
    iterations: int = 30  # iterations

    # %%
    from replication import parameters
    from replication.runs import spec, sweep

    globals().update(parameters.check(globals()))
    specs = spec.grid("qlearning", scenario=scenario, seeds=seeds, episodes=episodes,
                      iterations=iterations)
    table = sweep.run_sweep(specs)
    """
).lstrip()

#: The pipeline's own main on a folder holding only the tiny notebook.
_PIPELINE = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from replication import paths, pipeline
    paths.NOTEBOOKS = Path(sys.argv[1])
    pipeline.NOTEBOOKS = ("99_tiny",)
    sys.exit(pipeline.main(["--only", "99_tiny", "--seeds", "0", "1", "2", "--episodes", "2",
                            "--iterations", "30", "--scenario", "learnable"]))
    """
)


def _env(results: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("REPLICATION_")}
    env.update(REPLICATION_RESULTS=str(results), REPLICATION_WORKERS="1", PYTHONUNBUFFERED="1")
    env.pop("COLUMNS", None)
    return env


def _tiny_pipeline(tmp_path: Path, terminal: bool) -> str:
    """Runs the tiny pipeline with stderr on a pty (``terminal``) or a file; returns what
    reached stderr and stdout, in that order."""
    (REPO / "build").mkdir(exist_ok=True)  # the notebooks folder is inside the repository
    nbdir = Path(tempfile.mkdtemp(prefix="test-progress-", dir=REPO / "build"))
    try:
        (nbdir / "99_tiny.py").write_text(TINY_NOTEBOOK)
        return _run_tiny(tmp_path, nbdir, terminal)
    finally:
        shutil.rmtree(nbdir, ignore_errors=True)


def _run_tiny(tmp_path: Path, nbdir: Path, terminal: bool) -> str:
    out_file = tmp_path / f"out-{terminal}.txt"
    args = [PY, "-c", _PIPELINE, str(nbdir)]
    env = _env(tmp_path / f"results-{terminal}")
    with open(out_file, "w") as out:
        if not terminal:
            err_file = tmp_path / "err.txt"
            with open(err_file, "w") as err:
                code = subprocess.run(args, cwd=REPO, env=env, stdout=out, stderr=err, timeout=120)
            assert code.returncode == 0, err_file.read_text()[-3000:]
            return err_file.read_text() + out_file.read_text()
        master, slave = pty.openpty()
        chunks: list[bytes] = []

        def read():
            while True:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    return
                if not data:
                    return
                chunks.append(data)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=out, stderr=slave)
        os.close(slave)
        code = proc.wait(timeout=120)
        reader.join(10)
        os.close(master)
        text = b"".join(chunks).decode(errors="replace")
        assert code == 0, text[-3000:]
        return text + out_file.read_text()


#: A tqdm frame: a carriage return, then "... k/N runs [mm:ss elapsed, mm:ss left".
FRAME = re.compile(r"\r[^\r\n]*\d+/3 runs \[\d\d:\d\d elapsed, \d\d:\d\d left")


@pytest.mark.xdist_group("notebooks")
def test_in_a_terminal_a_sweep_draws_a_bar_with_time_left_and_no_shutdown_noise(tmp_path):
    text = _tiny_pipeline(tmp_path, terminal=True)
    assert FRAME.search(text), text[-3000:]
    assert FRAME.search(text).group(0).count("3/3") or "3/3 runs" in text  # it reached the end
    assert not re.search(r"\d+/3 done:", text)  # the bar, not the lines
    assert "Logging error" not in text and "KeyboardInterrupt" not in text, text[-3000:]


@pytest.mark.xdist_group("notebooks")
def test_in_a_log_file_a_sweep_prints_plain_lines_and_no_shutdown_noise(tmp_path):
    text = _tiny_pipeline(tmp_path, terminal=False)
    assert "\r" not in text, repr(text[-2000:])
    done = re.findall(r"\[99_tiny\] (\d)/3 done: .* left\)", text)
    assert done == ["1", "2", "3"], text[-3000:]
    assert "Logging error" not in text and "KeyboardInterrupt" not in text, text[-3000:]


def _signals_at_shutdown(manager_class) -> list[int]:
    """The signals ``manager_class`` sends a freshly started kernel while shutting it down."""
    sent: list[int] = []

    async def go():
        km = manager_class(kernel_name=pipeline.kernel_name())
        await km.start_kernel()
        client = km.client()
        client.start_channels()
        await client.wait_for_ready(timeout=60)
        real = km._async_signal_kernel

        async def spy(signum):
            sent.append(signum)
            await real(signum)

        km._async_signal_kernel = spy
        client.stop_channels()
        await km.shutdown_kernel()

    asyncio.run(go())
    return sent


def test_the_pipelines_kernel_manager_shuts_down_without_an_interrupt():
    from jupyter_client.manager import AsyncKernelManager

    assert signal.SIGINT in _signals_at_shutdown(AsyncKernelManager)  # jupyter_client's own
    assert signal.SIGINT not in _signals_at_shutdown(pipeline.kernel_manager_class())


# --- by hand: the scratch results directory and the warning ---------------------------------
_BY_HAND = textwrap.dedent(
    """
    import sys
    import nbformat
    from nbclient import NotebookClient
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(sys.argv[1])])
    NotebookClient(nb, kernel_name=sys.argv[2], timeout=120).execute()
    for out in nb.cells[0].outputs:
        print(out.get("text", ""), end="")
    """
)
_CELL = textwrap.dedent(
    """
    scenario: str = "learnable"  # scenario
    from replication import parameters, paths
    from replication.runs import progress
    globals().update(parameters.check(globals()))
    print("results:", paths.results(), "interactive:", progress.interactive())
    """
)


def _by_hand(env: dict[str, str]) -> str:
    proc = subprocess.run(
        [PY, "-c", _BY_HAND, _CELL, pipeline.kernel_name()],
        cwd=paths.NOTEBOOKS, env=env, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_a_notebook_run_by_hand_writes_to_scratch_unless_told_and_says_where(tmp_path):
    env = _env(tmp_path)
    given = env.pop("REPLICATION_RESULTS")
    out = _by_hand(env)
    scratch = progress.SCRATCH_RESULTS
    assert f"interactive run: results go to {scratch} (a scratch directory" in out, out
    assert f"results: {scratch} interactive: True" in out, out
    out = _by_hand({**env, "REPLICATION_RESULTS": given})
    assert f"results go to {given} ($REPLICATION_RESULTS)" in out, out
    assert f"results: {given} interactive: True" in out, out
    # Under the pipeline (its notebook's name set) nothing changes: no line, its results.
    out = _by_hand({**env, "REPLICATION_RESULTS": given, "REPLICATION_NOTEBOOK": "02_x"})
    assert "interactive run" not in out and f"results: {given} interactive: False" in out, out


def test_outside_a_kernel_nothing_is_interactive(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(paths.RESULTS_ENV, str(tmp_path))
    assert not progress.interactive()
    scenario = "learnable"  # noqa: F841 - read by check through the namespace
    namespace = {"__annotations__": {"scenario": str}, "scenario": "learnable"}
    from replication import parameters

    parameters.check(namespace)
    assert "interactive run" not in capsys.readouterr().out
    assert paths.results() == tmp_path


def test_the_estimate_is_runs_times_episodes_times_the_cap_times_the_constant():
    specs = spec.grid("qlearning", scenario="learnable", seeds=[0, 1, 2], episodes=100,
                      iterations=300)  # fmt: skip
    # 3 runs x 100 x 300 = 90 000 iterations x 1e-5 s, over 2 workers: 0.45 s
    assert progress.estimate_s(specs, workers=2) == pytest.approx(90_000 * 1e-5 / 2)
    assert progress.estimate_s(specs, workers=8) == pytest.approx(90_000 * 1e-5 / 3)
    assert progress.long_run_warning(specs, 2) is None
    # The paper's notebook 02 at its defaults: 15 runs x 1500 x 2000, 4.5e7 iterations on
    # 2 workers: 225 s, over the 180 s threshold: 4 min.
    paper = spec.grid("qlearning", scenario="gazebo", seeds=[0, 1, 2, 3, 4], episodes=1500,
                      iterations=2000, vary={"alpha": [0.7, 0.65, 0.8]})  # fmt: skip
    assert progress.estimate_s(paper, 2) == pytest.approx(15 * 1500 * 2000 * 1e-5 / 2)
    text = progress.long_run_warning(paper, 2)
    assert text.startswith("WARNING: this sweep trains 15 runs x 1500 episodes x up to 2000")
    assert "up to about 4 min on 2 worker(s), at 10 µs per iteration" in text


def test_an_interactive_sweep_estimated_long_warns_before_it_starts(monkeypatch, tmp_path, capsys):
    specs = spec.grid("qlearning", scenario="learnable", seeds=[0], episodes=2, iterations=20)
    monkeypatch.setattr(progress, "interactive", lambda: True)
    monkeypatch.setattr(progress, "default_style", lambda: "lines")
    sweep.run_sweep(specs, root=tmp_path / "a", workers=1)
    assert "WARNING" not in capsys.readouterr().out  # 40 iterations: no warning
    monkeypatch.setattr(progress, "WARN_AFTER_S", 0.0)
    sweep.run_sweep(specs, root=tmp_path / "b", workers=1)
    out = capsys.readouterr().out
    assert out.index("WARNING: this sweep trains 1 runs x 2 episodes") < out.index("sweep: 1 runs")
    sweep.run_sweep(specs, root=tmp_path / "b", workers=1)  # cached: nothing to train
    assert "WARNING" not in capsys.readouterr().out
    monkeypatch.setattr(progress, "interactive", lambda: False)
    sweep.run_sweep(specs, root=tmp_path / "c", workers=1)
    assert "WARNING" not in capsys.readouterr().out  # under the pipeline or a script
