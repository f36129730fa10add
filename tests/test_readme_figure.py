"""The README's figure is the one ``make demo`` writes, and its caption states that run's numbers.

``make readme-figure`` copies ``out/.../azimuth_compensation.svg`` of a demo run to
``docs/figures/demo_azimuth_compensation.svg``; the fit writes into every such SVG's
metadata the SHA-256 of the grid it was drawn from. The captions (README and docs home
page) give the demo's azimuth statistics; they are compared with a fit of the same grid
here.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from svg_reading import metadata, parse

import isp_jax as ij
from isp_jax.report.fit_report import grid_figures

ROOT = Path(__file__).resolve().parents[1]
FIGURE = ROOT / "docs" / "figures" / "demo_azimuth_compensation.svg"
PAGES = {"README.md": "docs/figures/demo_azimuth_compensation.svg",
         "docs/index.md": "figures/demo_azimuth_compensation.svg"}  # fmt: skip


def _info(path) -> dict:
    return metadata(parse(path))


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _caption(page: str) -> str:
    """The paragraph after the figure on ``page`` (README or the docs home page)."""
    text = (ROOT / page).read_text(encoding="utf-8")
    assert f"]({PAGES[page]})" in text, f"{page} does not show the demo's figure"
    return text.split(f"]({PAGES[page]})", 1)[1].split("\n\n")[1]


@pytest.fixture(scope="module")
def demo():
    """The fit ``make demo`` runs (``isp-jax fit`` on the embedded example, defaults)."""
    grid = ij.read_grid(ij.example_grid_path())
    return ij.fit(ij.build_problem(grid, model="kinematic", setup="paper")), grid


def test_the_committed_figure_was_drawn_from_the_demo_grid():
    info = _info(FIGURE)
    assert info["Source"] == f"isp-jax fit of {ij.example_grid_path().name}"
    assert info["isp_jax.grid_sha256"] == _sha256(ij.example_grid_path())


def test_a_fit_writes_the_tag_that_the_check_reads(demo, tmp_path):
    """The tag is what the fit writes (so the check above can fail: another grid, another
    hash)."""
    result, grid = demo
    files = grid_figures(result, grid, tmp_path)
    assert files[next(k for k in files if "Figure 8" in k)] == "azimuth_compensation.svg"
    info = _info(tmp_path / "azimuth_compensation.svg")
    assert info["isp_jax.grid_sha256"] == _sha256(grid.source)
    other = ij.example_grid_path("paper_table2")
    assert _sha256(other) != info["isp_jax.grid_sha256"]


@pytest.mark.parametrize("page", PAGES)
def test_the_caption_states_the_demo_statistics(page, demo):
    result, _ = demo
    stats = result.to_json()["residuals"]["az"]
    caption = _caption(page)
    before_min, before_max = (float(x) for x in re.search(
        r"before: min (-?[\d.]+)°, max (-?[\d.]+)°", caption).groups())  # fmt: skip
    rms = float(re.search(r"residual RMS ([\d.]+) arcsec", caption).group(1))
    assert before_min == pytest.approx(stats["before"]["min"] / 3600, abs=5e-4)
    assert before_max == pytest.approx(stats["before"]["max"] / 3600, abs=5e-4)
    assert rms == pytest.approx(stats["after"]["rms"], abs=5e-3)
    assert np.isfinite(stats["eta_only"]["variance"])
    assert "make demo" in caption
