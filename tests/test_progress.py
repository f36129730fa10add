"""Progress bars on stderr only when it is a terminal (``isp_jax._progress``)."""

import io
import os
import pty
import subprocess
import sys
import time

import pytest

from isp_jax import _progress
from isp_jax._progress import progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_not_a_terminal_draws_nothing_and_passes_the_items(capsys):
    items = list(progress(range(5), desc="work"))
    with progress(total=3, desc="by hand") as bar:
        bar.update(2)
        bar.set_postfix_str("x")
    assert items == [0, 1, 2, 3, 4]
    assert capsys.readouterr().err == ""


def _slowly(items):
    for item in items:
        time.sleep(0.15)  # beyond tqdm's least refresh interval (0.1 s)
        yield item


def test_a_terminal_gets_a_bar_with_the_time_left(monkeypatch):
    screen = _Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    bar = progress(_slowly(range(3)), total=3, desc="design of 10 poses", unit="stage")
    assert list(bar) == [0, 1, 2]
    text = screen.getvalue()
    assert "design of 10 poses" in text and "2/3" in text
    remaining = text.rsplit("2/3", 1)[1].split("<", 1)[1][:5]  # tqdm's [elapsed<remaining
    assert remaining[:2].isdigit() and remaining[2] == ":"


def test_bars_can_be_turned_off(monkeypatch):
    screen = _Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    monkeypatch.setattr(_progress, "ENABLED", [False])
    assert list(progress(range(3), desc="quiet")) == [0, 1, 2]
    assert screen.getvalue() == ""


def _sweep(tmp_path, *, terminal: bool) -> str:
    argv = [sys.executable, "-m", "isp_jax", "sweep", "--omega=-10:10:9", "--alpha=-5:5:5",
            "--chunk", "4", "--out", str(tmp_path / ("t" if terminal else "p"))]  # fmt: skip
    env = os.environ | {"ISP_JAX_CACHE_DIR": "off"}
    if not terminal:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env)
        assert proc.returncode == 0, proc.stderr
        return proc.stderr
    leader, follower = pty.openpty()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=follower, env=env)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:  # the process closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    assert proc.wait(timeout=300) == 0
    os.close(leader)
    return b"".join(chunks).decode(errors="replace")


@pytest.mark.slow
def test_a_sweep_shows_progress_on_a_terminal_only(tmp_path):
    assert "chunk" in _sweep(tmp_path, terminal=True)
    assert "chunk" not in _sweep(tmp_path, terminal=False)


def test_a_quiet_command_run_in_process_leaves_the_bars_as_they_were(tmp_path):
    # isp_jax.cli.main(["...", "--quiet"]) turns bars off for its own run only: a later
    # bar in the same process (a notebook, the next test) still draws on a terminal
    from isp_jax.cli import main

    assert _progress.ENABLED == [True]
    missing = tmp_path / "missing.csv"
    assert main(["fit", str(missing), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert _progress.ENABLED == [True]
