"""The ``isp-jax`` command as a process: exit codes, flushed output, no workers left.

:func:`isp_jax.cli.run` ends the process without the interpreter's teardown
(:func:`isp_jax.cli.exit_promptly`); these check that nothing a user sees is lost by it.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.filterwarnings("ignore")


def _command(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "isp_jax", *args],
        capture_output=True, text=True, check=False, timeout=300,
        env=os.environ | (env or {}),
    )  # fmt: skip


def _children_of(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return out


def test_fit_process_exits_0_with_its_output_flushed_and_written(tmp_path):
    out = tmp_path / "res"
    proc = _command("fit", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == f"report: {out / 'report.md'}"
    fit = json.loads((out / "fit.json").read_text())
    assert fit["converged"] is True
    for name in ("report.md", "residuals.csv", "residual_maps.png", "envelope.svg"):
        assert (out / name).stat().st_size > 0, name


ROOT = Path(__file__).resolve().parents[1]
RUN = "tests/data/auxtel_20220406.dat"

#: the command in a fresh process, then its figure workers and what it imported (JSON)
_RUNNER = """
import json, sys
from isp_jax.cli import main
from isp_jax.report import figure_worker
code = main(sys.argv[1:])
print(json.dumps({"code": code, "workers": len(figure_worker._WORKERS),
                  "loaded": sorted(m for m in ("matplotlib", "PIL") if m in sys.modules)}))
"""


def test_a_pointing_fit_draws_svg_figures_without_matplotlib_or_a_worker(tmp_path):
    """``isp-jax fit RUN.dat --out D``: every figure an SVG drawn in the process, embedded in
    the one-file report; matplotlib never imported, no figure worker started."""
    out = tmp_path / "fit"
    done = subprocess.run([sys.executable, "-c", _RUNNER, "fit", RUN, "--out", str(out),
                           "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=120,
                          env=os.environ | {"PYTHONPATH": str(ROOT)})  # fmt: skip
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {"code": 0, "workers": 0, "loaded": []}, done.stderr[-2000:]
    names = {p.name for p in out.iterdir()}
    figures = {"sky_residuals.svg", "residuals_vs_axes.svg", "residual_histogram.svg",
               "correlation.svg", "envelope.svg"}  # fmt: skip
    assert figures <= names and not [n for n in names if n.endswith(".png")]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/svg+xml;base64,") == len(figures)


def test_only_a_grids_fit_asks_for_the_matplotlib_worker(tmp_path):
    from isp_jax.data import example_grid_path, load_input
    from isp_jax.workflows.fit import draws_matplotlib

    assert draws_matplotlib(None) and draws_matplotlib(example_grid_path())
    assert draws_matplotlib(load_input(example_grid_path()))
    assert not draws_matplotlib(ROOT / RUN) and not draws_matplotlib(load_input(ROOT / RUN))
    assert draws_matplotlib(ROOT / RUN, "grid")  # the format named decides
    assert not draws_matplotlib(example_grid_path(), "tpoint")
    assert not draws_matplotlib(tmp_path / "missing.dat")  # the fit says what is wrong


def test_bad_input_process_exits_2_with_one_line(tmp_path):
    proc = _command("fit", "--free", "nonsense", "--out", str(tmp_path / "res"))
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.startswith("isp-jax")]
    assert len(lines) == 1 and "unknown terms ['nonsense']" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "res").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_no_figure_worker_outlives_the_command(tmp_path):
    """The figure workers (forked) are stopped by the exit handlers the prompt exit runs."""
    script = (
        "import os, sys; sys.argv = ['isp-jax', 'fit', '--out', sys.argv[1]];"
        "print(os.getpid(), flush=True); from isp_jax.cli import run; run()"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script, str(tmp_path / "res")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    pid = int(proc.stdout.readline())
    seen: set[int] = set()
    while proc.poll() is None:
        seen.update(_children_of(pid))
        time.sleep(0.05)
    assert proc.returncode == 0
    assert seen, "the command started no figure worker: the test checks nothing"
    deadline = time.monotonic() + 5.0
    alive = [c for c in seen if os.path.exists(f"/proc/{c}")]
    while alive and time.monotonic() < deadline:
        time.sleep(0.05)
        alive = [c for c in seen if os.path.exists(f"/proc/{c}") and _is_running(c)]
    assert not alive


def _is_running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_the_command_raises_the_collector_thresholds_and_exits_with_mains_code(monkeypatch):
    import isp_jax.cli as cli

    seen = {}

    def fake_main():
        seen["thresholds"] = gc.get_threshold()
        return 3

    def fake_exit(code):
        raise SystemExit(code)

    monkeypatch.setattr(cli, "main", fake_main)
    monkeypatch.setattr(cli, "exit_promptly", fake_exit)
    before = gc.get_threshold()
    try:
        with pytest.raises(SystemExit) as stop:
            cli.run()
    finally:
        gc.set_threshold(*before)
    assert stop.value.code == 3 and seen["thresholds"] == cli.GC_THRESHOLDS


def test_a_reader_that_goes_away_ends_the_command_silently_with_141(tmp_path):
    """``isp-jax fit | head -1``: no error line, exit 141 (128 + SIGPIPE), results written."""
    out = tmp_path / "res"
    proc = subprocess.Popen(
        [sys.executable, "-m", "isp_jax", "fit", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    proc.stdout.readline()
    proc.stdout.close()  # as `head -1` does after its line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, err
    assert "error" not in err and "Traceback" not in err
    assert json.loads((out / "fit.json").read_text())["converged"] is True


def _session_members(sid: int) -> list[int]:
    """The live processes of session ``sid`` (Linux /proc: field 6 of stat is the session)."""
    members = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:  # ended while we looked
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                members.append(int(entry))
    return members


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("extra", [[], ["--max-steps", "-1"]], ids=["bad run", "bad option"])
def test_a_fit_that_fails_after_its_workers_started_leaves_nothing_running(tmp_path, extra):
    """The figure workers start once the input is read as a grid (cli/fit.py; this file
    is, by the format's fallback): a run that turns out unreadable, or a bad option, ends
    with exit 2, one line, and no process of its session left (the unused workers are
    killed, not waited for)."""
    bad = tmp_path / "run.dat"
    bad.write_text("not a pointing run\n1 2 3\n", encoding="utf-8")
    with subprocess.Popen(
        [sys.executable, "-m", "isp_jax", "fit", str(bad), "--out", str(tmp_path / "res"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    ) as proc:  # fmt: skip
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 2, err
        assert _session_members(proc.pid) == []  # checked at once: no grace period
    assert len([line for line in err.splitlines() if line.startswith("isp-jax fit")]) == 1
    assert "Traceback" not in err and not (tmp_path / "res").exists()
