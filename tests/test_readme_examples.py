"""The README's examples run as written: its command-line and Python blocks, in a fresh
folder, in order (``make demo``/``make test`` of the quickstart are CI's own commands)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```(sh|python)\n(.*?)^```", re.MULTILINE | re.DOTALL)


def _blocks(section: str) -> list[tuple[str, str]]:
    """The code blocks (language, text) of the README section titled ``section``."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    body = readme.split(f"\n## {section}\n", 1)[1].split("\n## ", 1)[0]
    return BLOCK.findall(body)


def _env() -> dict[str, str]:
    bin_dir = str(Path(sys.executable).parent)  # isp-jax of this interpreter
    return {**os.environ, "PATH": os.pathsep.join([bin_dir, os.environ.get("PATH", "")]),
            "MPLBACKEND": "Agg"}  # fmt: skip


def test_the_readme_has_one_cli_and_one_python_example():
    assert [lang for lang, _ in _blocks("From the command line")] == ["sh"]
    assert [lang for lang, _ in _blocks("From Python")] == ["python"]
    quickstart = _blocks("Quickstart")
    assert quickstart == [("sh", quickstart[0][1])] and "make demo" in quickstart[0][1]
    assert "make test" in quickstart[0][1]


@pytest.mark.slow
def test_the_command_line_example_runs_as_written(tmp_path):
    ((_, script),) = _blocks("From the command line")
    assert "> truth.json" in script  # the truth file is an input, written first
    proc = subprocess.run(["bash", "-e", "-c", script], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "verdict: TRUSTED" in proc.stdout
    assert (tmp_path / "grid.csv").is_file() and (tmp_path / "fitted" / "fit.json").is_file()


def test_the_python_example_runs_as_written(tmp_path):
    ((_, code),) = _blocks("From Python")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(),
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("trusted: True")
    assert any(line.startswith("ac_zero_az") and "arcsec" in line for line in lines[1:])


def test_the_readme_says_where_the_command_lives_and_how_long_make_takes():
    """After ``make demo`` the command is in ``.venv/bin/``: the README says so (activation
    or the path) before its first command-line example, and gives ``make test``/``make docs``
    a time hint."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    before_cli = readme.split("\n## From the command line\n", 1)[0]
    assert "source .venv/bin/activate" in before_cli and ".venv/bin/isp-jax" in before_cli
    assert re.search(r"make test .*minutes", before_cli)
    assert re.search(r"`make docs`[^.]*minutes", readme)


def test_isp_jax_version_prints_the_package_version():
    from isp_jax import __version__

    proc = subprocess.run([sys.executable, "-m", "isp_jax", "--version"], env=_env(),
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"isp-jax {__version__}"


def test_no_page_points_to_a_readme_section_that_does_not_exist():
    """Pages once cited README sections ("TPOINT terms: what was verified") that moved to
    the documentation: every citation of a README section names one of its headings."""
    headings = set(re.findall(r"^#+ (.+)$", (ROOT / "README.md").read_text(), re.MULTILINE))
    pages = [*ROOT.glob("docs/**/*.md"), ROOT / "notebooks" / "notebook_cells.py"]
    cited = [(p.name, m) for p in pages
             for m in re.findall(r"README(?:'s)?[,:]? \"([^\"]+)\"", p.read_text())]  # fmt: skip
    assert [c for c in cited if c[1] not in headings] == []
    tables = [p.name for p in pages if "the README's table" in p.read_text()]
    assert tables == []


def test_the_docs_site_links_work_from_the_file_system():
    """The README says to open ``site/index.html``: under ``file://`` a link to a folder
    shows its listing, so the site's pages are ``name.html`` files, not ``name/``."""
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert re.search(r"^use_directory_urls: false\b", config, re.MULTILINE)
