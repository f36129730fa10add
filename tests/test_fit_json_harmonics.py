"""What a sky model's held harmonics add over the sky (``sky_harmonics.svg``'s numbers),
computed by the fit's numbers (workflows/fit_json.py), checked against the harmonics'
formulas written out here (TPOINT manual: ``HASA2: dA = HASA2 sin 2A``, ``HECE: dE =
HECE cos E``; on the sky ``dA cos E``)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from isp_jax.io.tpoint_file import read_tpoint
from isp_jax.problem import ProblemInfo
from isp_jax.workflows.fit_json import harmonics_map

RUN = Path(__file__).parent / "data" / "auxtel_20220406.dat"


def _problem(fixed, sky_model=None):
    """What harmonics_map reads of a problem: its held terms and its typed info."""
    return SimpleNamespace(fixed=fixed, info=ProblemInfo(sky_model=sky_model))


def test_harmonics_map_is_the_held_harmonics_on_the_sky_grid_then_the_stars():
    run = read_tpoint(RUN)
    held = {"IA": 30.0, "HASA2": 5.0, "HECE": -2.5}  # IA: a standard term, not drawn
    problem = _problem(held, sky_model={"method": "smooth"})
    found = harmonics_map(run, problem)
    n_grid = 24 * 10  # azimuth every 15 deg, elevation 15 to 82.5 deg every 7.5 deg
    assert found.az.size == found.el.size == n_grid + run.n_obs
    np.testing.assert_allclose(found.az[n_grid:], run.obs_az)
    np.testing.assert_allclose(found.el[n_grid:], run.obs_el)
    grid_deg = np.degrees([found.az[:n_grid], found.el[:n_grid]])
    np.testing.assert_allclose([grid_deg.min(1), grid_deg.max(1)], [[0, 15], [345, 82.5]])
    az, el = found.az, found.el
    np.testing.assert_allclose(found.d_x, 5.0 * np.sin(2 * az) * np.cos(el), atol=1e-9)
    np.testing.assert_allclose(found.d_y, -2.5 * np.cos(el), atol=1e-9)


def test_no_harmonics_map_without_a_sky_model_or_without_held_harmonics():
    run = read_tpoint(RUN)
    harmonic = {"HASA2": 5.0}
    assert harmonics_map(run, _problem(harmonic)) is None
    standard = _problem({"IA": 3.0}, sky_model={"method": "smooth"})
    assert harmonics_map(run, standard) is None
