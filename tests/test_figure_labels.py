"""Figures name the axes by the setup's own commands: the paper's words (turntable azimuth Ω)
only for the paper's setups, the command names for any other; values carry their units."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from svg_reading import axis_maps, elements, frames, parse

import isp_jax as ij
from isp_jax.cli import main
from isp_jax.report.fit_report import grid_figures
from isp_jax.report.plot_common import command_label

YAW_PITCH = """
name = "yaw_pitch"
target = "mirror"
[[joints]]
name = "yaw"
axis = "z"
command = "yaw"
[[joints]]
name = "pitch"
axis = "x"
command = "pitch"
range_deg = [-60, 60]
"""


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures closed by the plotting functions, kept for inspection."""
    kept, close = [], plt.close

    def keep(fig=None):
        kept.append(fig)
        close(fig)

    monkeypatch.setattr(plt, "close", keep)
    return kept


def _labels(fig) -> set[str]:
    return {t for ax in fig.axes for t in (ax.get_xlabel(), ax.get_ylabel()) if t}


def test_command_labels():
    assert command_label("turntable_az", "paper") == "turntable azimuth Ω (°)"
    assert command_label("turntable_el", "elevation_outer") == "turntable elevation α (°)"
    assert command_label("turntable_az", "my_rig") == "turntable_az command (°)"
    assert command_label("yaw") == "yaw command (°)"


def _svg_texts(path) -> list[str]:
    return [t.text for t in elements(parse(path), "text")]


def test_a_custom_setup_fit_labels_its_own_commands(tmp_path):
    setup = tmp_path / "yaw_pitch.toml"
    setup.write_text(YAW_PITCH)
    # inside the autocollimator's +-5 deg field, as simulate_grid requires
    poses = np.meshgrid(np.radians(np.arange(-4.0, 4.1, 2.0)), np.radians([-3.0, 0.0, 3.0]))
    grid = ij.simulate_grid(setup=str(setup), truth_arcsec={"yaw_zero": 30.0},
                            noise_arcsec=1.0, poses=tuple(p.ravel() for p in poses))  # fmt: skip
    problem = ij.build_problem(grid, model="kinematic", setup=str(setup),
                               free=["yaw_zero", "pitch_zero"])  # fmt: skip
    files = grid_figures(ij.fit(problem), grid, tmp_path)
    maps = _svg_texts(tmp_path / "residual_maps.svg")
    assert "residual_maps.svg" in files.values()
    assert {"yaw command (°)", "pitch command (°)"} <= set(maps)
    assert not any("Ω" in t or "turntable" in t for t in maps), maps
    colour_bars = [t for t in maps if t.startswith("residual (")]
    assert colour_bars and all("arcsec" in t for t in colour_bars)


def test_the_paper_fit_figure_has_its_full_fit_panel_in_arcsec(tmp_path):
    grid = ij.read_grid(ij.example_grid_path())
    result = ij.fit(ij.build_problem(grid, model="kinematic", setup="paper"))
    grid_figures(result, grid, tmp_path)
    path = tmp_path / "azimuth_compensation.svg"
    texts = _svg_texts(path)
    assert "Azimuth readout error over the grid, before and after compensation" in texts
    units = [t for t in texts if t.startswith("azimuth error")]
    assert units == ["azimuth error (°)", "azimuth error (arcsec)"]  # the η panel shares °
    root = parse(path)
    full_fit = frames(root)[2]
    y_of = axis_maps(root, full_fit)[1]
    low, high = y_of(full_fit[3]), y_of(full_fit[1])
    assert 1.0 < high - low < 60.0  # arcsec: the residual of a 2-arcsec grid, not flat
    assert texts.count("turntable azimuth Ω (°)") == 3


def test_a_sweep_of_a_custom_setup_labels_its_own_commands(tmp_path, drawn):
    setup = tmp_path / "yaw_pitch.toml"
    setup.write_text(YAW_PITCH)
    rc = main(["sweep", "--quantity", "gap_el", "--setup", str(setup), "--omega=-10:10:3",
               "--alpha=-5:5:3", "--out", str(tmp_path / "sweep")])  # fmt: skip
    assert rc == 0
    (fig,) = drawn
    assert _labels(fig) >= {"yaw command (°)", "pitch command (°)"}
    assert not any("Ω" in t for t in _labels(fig))


def test_equatorial_residuals_against_hour_angle_and_declination(tmp_path):
    """TPOINT's plots of an equatorial run: the residuals against hour angle (hours) and
    declination, the on-sky channel named dH cos D (an SVG, read back)."""
    from svg_reading import axis_maps, centres, elements, frames, inside, parse

    from isp_jax.report.plot_pointing import plot_residuals_vs_axes

    ha, dec = np.radians([-45.0, 0.0, 30.0]), np.radians([10.0, 20.0, 40.0])
    root = parse(plot_residuals_vs_axes(ha, dec, np.ones(3), np.zeros(3), tmp_path / "r.svg",
                                        labels=("hour angle", "declination")))  # fmt: skip
    texts = {t.text for t in elements(root, "text")}
    assert {"hour angle (h)", "declination (deg)", "dH cos D (arcsec)", "dD (arcsec)"} <= texts
    frame = frames(root)[0]  # the fitted stars' dH cos D against the hour angle
    x_of, _ = axis_maps(root, frame)
    drawn = inside(centres(root, "star"), frame)
    np.testing.assert_allclose(np.sort(x_of(drawn[:, 0])), [-3.0, 0.0, 2.0], atol=0.01)
