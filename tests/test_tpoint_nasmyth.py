"""NRX and NRY (Nasmyth rotator displacement) pinned on TPOINT's manual model of the real
AuxTel run of 2020-02-19 (``: ROTNR``, 18 stars; tests/data/README-auxtel.md)."""

from pathlib import Path

import numpy as np

from isp_jax import fit
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod
from isp_jax.pointing import sky_stats, tpoint_problem
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
RUN = DATA / "auxtel_20200219.dat"
MANUAL = DATA / "auxtel_20200219_manual.mod"  # IE IA CA AN AW NRX NRY


def _tpoint_sigma(result, n):
    return np.asarray(result.stderr) * np.sqrt((2 * n - len(result.names)) / n)


def test_tpoints_model_with_nrx_and_nry_is_reproduced():
    run, model = read_tpoint(RUN), read_mod(MANUAL)
    assert run.n_used == model.n_obs == 18 and "ROTNR" in run.options
    result = fit(tpoint_problem(run, ",".join(model.names)))
    assert result.converged and result.names == model.names
    sigmas = np.array(model.sigmas)
    # measured: at most 0.011 sigma (CA); sigmas within 0.33 %; sky RMS 22.254 vs 22.266
    np.testing.assert_array_less(np.abs(result.value - np.array(model.values)), 0.05 * sigmas)
    np.testing.assert_allclose(_tpoint_sigma(result, 18), sigmas, rtol=0.01)
    stats = sky_stats(result.problem, result.value)
    np.testing.assert_allclose(stats["sky_rms_arcsec"], model.rms_arcsec, atol=0.02)


def test_the_signs_of_nrx_and_nry_are_what_pins_them():
    """The same fit with the elevation part of NRX or of NRY reversed (the other sense of
    rotation with the elevation) moves a coefficient by 0.15 and 0.7 sigma."""
    run, model = read_tpoint(RUN), read_mod(MANUAL)
    names = list(model.names)
    matrix, target = design(run, names)
    n = run.n_used
    sigmas = np.array(model.sigmas)

    def worst(flip):
        m = matrix.copy()
        m[n:, names.index(flip)] *= -1
        theta = np.linalg.lstsq(m, target, rcond=None)[0]
        return np.max(np.abs(theta - np.array(model.values)) / sigmas)

    theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
    assert np.max(np.abs(theta - np.array(model.values)) / sigmas) < 0.02
    assert worst("NRX") > 0.1 and worst("NRY") > 0.5


def test_nrx_and_nry_are_the_rotated_displacement():
    """(dA cos E, dE) = R(-E) (NRX, NRY): horizontal at the horizon, vertical at the zenith."""
    from isp_jax.models.tpoint.terms import lookup

    el = np.deg2rad(np.array([0.0, 30.0, 60.0, 89.0]))
    az = np.zeros_like(el)
    for name, want in (("NRX", (np.cos(el), -np.sin(el))), ("NRY", (np.sin(el), np.cos(el)))):
        d_a, d_e = lookup(name).basis(az, el)
        np.testing.assert_allclose(np.asarray(d_a) * np.cos(el), want[0], atol=1e-12)
        np.testing.assert_allclose(np.asarray(d_e), want[1], atol=1e-12)
