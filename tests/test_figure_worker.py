"""Figures drawn by the worker process (isp_jax.report.figure_worker): same files, errors
raised, a dead worker replaced by drawing in this process, the result folder complete or
absent, and a worker whose parent goes away ends without a traceback. The worker draws a
grid's matplotlib maps (isp_jax.report.plot_grid); the SVG figures are drawn in the
command's process (tests/test_svg_figures.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import isp_jax
from isp_jax.build import build_problem
from isp_jax.data import example_grid_path, read_grid
from isp_jax.report import figure_worker as figures
from isp_jax.report import fit_report
from isp_jax.report.plot_grid import plot_residual_maps
from isp_jax.workflows.fit import CalibrationResult

#: the worker's job of these tests, a small map of two poses (then its path)
MAP = (plot_residual_maps, np.array([0.0, 10.0]), np.array([0.0, 10.0]),
       {"az": np.array([1.0, -1.0])})  # fmt: skip


def write_fit_outputs(out, result, source):
    """The result folder of the fit ``result`` of ``source``, as the fit workflow writes it."""
    return CalibrationResult.of_fit(result, source).write(out) / "report.md"


@pytest.fixture(scope="module")
def fitted():
    grid = read_grid(example_grid_path())
    return isp_jax.fit(build_problem(grid, model="kinematic")), grid


@pytest.fixture
def worker(monkeypatch):
    monkeypatch.setenv("ISP_JAX_FIGURE_WORKERS", "1")
    assert figures.start_worker()
    yield figures._WORKERS[0]
    figures.stop_workers()


def _pngs(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.png"))}


def test_the_worker_draws_the_same_files(fitted, tmp_path, worker):
    result, grid = fitted
    write_fit_outputs(tmp_path / "worker", result, grid)
    assert not worker["pending"]
    figures.stop_workers()
    write_fit_outputs(tmp_path / "here", result, grid)
    drawn = _pngs(tmp_path / "worker")
    html = (tmp_path / "worker" / "report.html").read_text()
    assert html == (tmp_path / "here" / "report.html").read_text()  # figures embedded
    assert set(drawn) == {"azimuth_compensation.png", "residual_maps.png"}
    assert drawn == _pngs(tmp_path / "here")


def test_a_figure_error_in_the_worker_is_raised(tmp_path, worker):
    missing = tmp_path / "no such folder" / "residual_maps.png"
    figures.render(*MAP, missing)
    assert worker["pending"]  # handed to the worker, not drawn here
    with pytest.raises(FileNotFoundError):
        figures.wait_rendered()


def test_figures_of_a_dead_worker_are_drawn_here(tmp_path, worker):
    figures.render(*MAP, tmp_path / "one.png")
    worker["process"].kill()
    worker["process"].wait()
    figures.render(*MAP, tmp_path / "two.png")
    figures.wait_rendered()
    assert (tmp_path / "one.png").stat().st_size > 0 and (tmp_path / "two.png").stat().st_size > 0
    assert not figures._WORKERS


def test_a_failed_figure_leaves_no_result_folder(fitted, tmp_path, worker, monkeypatch):
    result, grid = fitted
    real = figures.render

    def broken(function, *args, **kwargs):  # the worker gets a path it cannot write
        if function is plot_residual_maps:
            args = (*args[:-1], tmp_path / "missing" / "residual_maps.png")
        real(function, *args, **kwargs)

    monkeypatch.setattr(fit_report, "render", broken)
    with pytest.raises(FileNotFoundError):
        write_fit_outputs(tmp_path / "out", result, grid)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
@pytest.mark.skipif(not figures.CAN_FORK, reason="the sibling worker is forked (Linux)")
def test_two_workers_one_forked_draw_the_same_files(fitted, tmp_path, monkeypatch):
    result, grid = fitted
    monkeypatch.setenv("ISP_JAX_FIGURE_WORKERS", "2")
    assert figures.start_worker()
    try:
        assert len(figures._WORKERS) == 2 and isinstance(
            figures._WORKERS[1]["process"], figures._Forked
        )
        write_fit_outputs(tmp_path / "workers", result, grid)
        assert all(not w["pending"] for w in figures._WORKERS)
        forked = figures._WORKERS[1]["process"]
    finally:
        figures.stop_workers()
    assert forked.stdin.closed and forked.stdout.closed and not figures._WORKERS
    write_fit_outputs(tmp_path / "here", result, grid)
    assert _pngs(tmp_path / "workers") == _pngs(tmp_path / "here")
    assert len(_pngs(tmp_path / "here")) == 2


@pytest.mark.skipif(not figures.CAN_FORK, reason="the sibling worker is forked (Linux)")
def test_figures_of_a_dead_forked_worker_are_drawn_here(tmp_path, monkeypatch):
    monkeypatch.setenv("ISP_JAX_FIGURE_WORKERS", "2")
    assert figures.start_worker()
    try:
        first, forked = figures._WORKERS
        first["process"].kill()  # the forked one keeps its own pipes: still drawing
        first["process"].wait()
        for name in ("one", "two", "three"):
            figures.render(*MAP, tmp_path / f"{name}.png")
        figures.wait_rendered()
    finally:
        figures.stop_workers()
    assert all((tmp_path / f"{n}.png").stat().st_size > 0 for n in ("one", "two", "three"))


_PARENT = """
import sys, numpy as np
from isp_jax.report import figure_worker
from isp_jax.report.plot_grid import plot_residual_maps
from isp_jax.workflows.fit import CalibrationResult
assert figure_worker.start_worker()
for k in range(4):
    figure_worker.render(plot_residual_maps, np.array([0.0, 10.0]), np.array([0.0, 10.0]),
                         {"az": np.array([1.0, -1.0])}, sys.argv[1] + f"/{k}.png")
print("handed", flush=True)
sys.stdin.read()  # the test kills us here, before a reply is read
"""


@pytest.mark.skipif(not figures.CAN_FORK, reason="POSIX processes and signals")
def test_a_worker_whose_parent_is_killed_ends_without_a_traceback(tmp_path):
    env = {**os.environ, "ISP_JAX_FIGURE_WORKERS": "2"}
    with subprocess.Popen(
        [sys.executable, "-c", _PARENT, str(tmp_path)], env=env, stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    ) as proc:  # fmt: skip
        assert proc.stdout.readline() == "handed\n"
        proc.kill()  # the workers now write their replies into pipes nobody reads
        # stderr ends when the last worker, which holds it too, has ended
        _, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr and "Error" not in stderr, stderr


@pytest.mark.skipif(not figures.CAN_FORK, reason="POSIX file descriptors")
def test_the_workers_draw_with_stdout_and_stderr_closed(tmp_path):
    """With fds 1 and 2 closed the workers' pipes may get their numbers: they must not clash
    with the workers' own streams."""
    code = (
        _PARENT.replace("sys.stdin.read()", "figure_worker.wait_rendered(); "
                        "assert len(figure_worker._WORKERS) == 2  # none died")
        .replace('print("handed", flush=True)', "")
        .replace("assert figure_worker.start_worker()",
                 "import os; os.close(1); os.close(2); assert figure_worker.start_worker()")
    )  # fmt: skip
    env = {**os.environ, "ISP_JAX_FIGURE_WORKERS": "2"}
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env,
                          stdin=subprocess.DEVNULL, timeout=120)  # fmt: skip
    assert proc.returncode == 0
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [f"{k}.png" for k in range(4)]


def test_the_warm_up_figure_is_closed_and_writes_nothing(tmp_path, monkeypatch):
    from isp_jax.report.plot_common import pyplot, warm_up

    monkeypatch.chdir(tmp_path)
    before = set(pyplot().get_fignums())
    warm_up()
    assert set(pyplot().get_fignums()) == before
    assert not list(tmp_path.iterdir())


def _session_members(sid: int) -> list[int]:
    """The live processes of session ``sid`` (Linux /proc: field 6 of stat is the session)."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended while we looked
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            members.append(int(stat.parent.name))
    return members


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="Linux /proc")
def test_a_command_leaves_no_worker_running_when_it_exits(tmp_path):
    """Regression: the forked worker was left to end on its own after the command had exited."""
    code = (
        "from isp_jax.cli.process import start_command_process, exit_promptly\n"
        "start_command_process()\n"
        + _PARENT.replace('print("handed", flush=True)', "figure_worker.wait_rendered()")
        .replace("sys.stdin.read()  # the test kills us here, before a reply is read",
                 "exit_promptly(0)")
    )  # fmt: skip
    env = {**os.environ, "ISP_JAX_FIGURE_WORKERS": "2"}
    with subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], env=env,
                          start_new_session=True, stdin=subprocess.DEVNULL) as proc:  # fmt: skip
        assert proc.wait(timeout=120) == 0
        assert _session_members(proc.pid) == []  # checked at once: no grace period
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [f"{k}.png" for k in range(4)]
