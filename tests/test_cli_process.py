"""The ``isp-jax`` command as a process: exit codes, flushed output, nothing left running.

:func:`isp_jax.cli.run` ends the process without the interpreter's teardown
(:func:`isp_jax.cli.exit_promptly`); these check that nothing a user sees is lost by it.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.filterwarnings("ignore")


def _command(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "isp_jax", *args],
        capture_output=True, text=True, check=False, timeout=300,
        env=os.environ | (env or {}),
    )  # fmt: skip


def test_fit_process_exits_0_with_its_output_flushed_and_written(tmp_path):
    out = tmp_path / "res"
    proc = _command("fit", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == f"report: {out / 'report.md'}"
    fit = json.loads((out / "fit.json").read_text())
    assert fit["converged"] is True
    for name in ("report.md", "residuals.csv", "residual_maps.svg", "envelope.svg"):
        assert (out / name).stat().st_size > 0, name


ROOT = Path(__file__).resolve().parents[1]
RUN = "tests/data/auxtel_20220406.dat"

#: the command in a fresh process, then its child processes and what it imported (JSON)
_RUNNER = """
import json, multiprocessing, sys
from isp_jax.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, "children": len(multiprocessing.active_children()),
                  "loaded": sorted(m for m in ("matplotlib", "PIL") if m in sys.modules)}))
"""

_FIGURES = {
    "run": {"sky_residuals.svg", "residuals_vs_axes.svg", "residual_histogram.svg",
            "correlation.svg", "envelope.svg"},
    "grid": {"azimuth_compensation.svg", "residual_maps.svg", "correlation.svg",
             "envelope.svg"},
}  # fmt: skip


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("kind", ["run", "grid"])
def test_a_fit_draws_svg_figures_without_matplotlib_and_leaves_nothing_running(tmp_path, kind):
    """``isp-jax fit RUN.dat --out D`` and ``isp-jax fit --out D`` (the embedded grid):
    every figure an SVG drawn in the process, embedded in the one-file report; matplotlib
    never imported, no child process started, none of the command's session left after
    it."""
    out = tmp_path / "fit"
    source = [RUN] if kind == "run" else []
    with subprocess.Popen([sys.executable, "-c", _RUNNER, "fit", *source, "--out", str(out),
                           "--quiet"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, start_new_session=True,
                          env=os.environ | {"PYTHONPATH": str(ROOT)}) as proc:  # fmt: skip
        stdout, stderr = proc.communicate(timeout=300)
        assert _session_members(proc.pid) == []
    report = json.loads(stdout.strip().splitlines()[-1])
    assert report == {"code": 0, "children": 0, "loaded": []}, stderr[-2000:]
    names = {p.name for p in out.iterdir()}
    assert _FIGURES[kind] <= names and not [n for n in names if n.endswith(".png")]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/svg+xml;base64,") == len(_FIGURES[kind])


def test_bad_input_process_exits_2_with_one_line(tmp_path):
    proc = _command("fit", "--free", "nonsense", "--out", str(tmp_path / "res"))
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.startswith("isp-jax")]
    assert len(lines) == 1 and "unknown terms ['nonsense']" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "res").exists()


def test_the_command_raises_the_collector_thresholds_and_exits_with_mains_code(monkeypatch):
    import isp_jax.cli as cli

    seen = {}
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)  # restored afterwards

    def fake_main():
        seen["thresholds"] = gc.get_threshold()
        seen["blas"] = os.environ.get("OPENBLAS_NUM_THREADS")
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
    assert seen["blas"] == "1"  # before numpy loads OpenBLAS (cli/process.py)


def test_the_command_keeps_the_users_blas_threads(monkeypatch):
    from isp_jax.cli import process

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    before = gc.get_threshold()
    try:
        process.start_command_process()
    finally:
        gc.set_threshold(*before)
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"


def test_the_command_imports_numpy_after_setting_blas_threads():
    """``isp_jax.cli`` itself imports no numpy: its OpenBLAS reads the thread count that
    :func:`isp_jax.cli.process.start_command_process` sets."""
    done = subprocess.run([sys.executable, "-c", "import sys, isp_jax.cli; "
                           "print('numpy' in sys.modules)"], capture_output=True, text=True,
                          check=True, timeout=60)  # fmt: skip
    assert done.stdout.strip() == "False"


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
def test_a_fit_that_fails_leaves_nothing_running(tmp_path, extra):
    """A file read as a grid (by the format's fallback) that turns out unreadable, or a bad
    option, ends with exit 2, one line, and no process of its session left."""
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
