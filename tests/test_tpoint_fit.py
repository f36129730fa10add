"""TPOINT terms, the alt-az kinematic model and pointing reports on real data."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax import fit
from isp_jax.errors import InputError
from isp_jax.io import read_tpoint
from isp_jax.kinds.mounts.altaz import (
    DEFAULT_FREE,
    TPOINT_FROM_CHAIN,
    from_tpoint,
    to_tpoint,
)
from isp_jax.models.chain import readout
from isp_jax.models.tpoint import DEFAULT_TERMS, corrections, parse_terms
from isp_jax.pointing import altaz_kinematic_problem, sky_stats, tpoint_problem
from isp_jax.report.plot_pointing import plot_sky_residuals
from isp_jax.report.pointing import (
    coefficient_table,
    outliers_markdown,
    stats_markdown,
)
from isp_jax.selection.auto import flag_outliers
from isp_jax.units import ARCSEC

MMT = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"
#: published beside the run (pytelpoint notebooks/dev.ipynb), arcsec
REFERENCE = {
    "IA": 1209.2612,
    "IE": -2.9933,
    "NPAE": -3.4724,
    "CA": -5.9455,
    "AN": 2.4950,
    "AW": -10.3347,
    "TF": 21.4118,
    "TX": -2.7165,
}


@pytest.fixture(scope="module")
def run():
    return read_tpoint(MMT)


@pytest.fixture(scope="module")
def eight_term_fit(run):
    return fit(tpoint_problem(run, "IA,IE,NPAE,CA,AN,AW,TF,TX"))


def _readme_corrections(values, a_south_rad, e_rad):
    """The README's equations, verbatim, azimuth from South (an independent transcription)."""
    ia, ie, npae, ca, an, aw, tf, tx = (values[k] for k in DEFAULT_TERMS)
    s, c, t = np.sin(a_south_rad), np.cos(a_south_rad), np.tan(e_rad)
    d_a = -ia - an * s * t - aw * c * t - ca / np.cos(e_rad) - npae * t
    d_e = ie - an * c + aw * s - tf * np.cos(e_rad) - tx / t
    return d_a, d_e


def test_corrections_are_the_readme_equations_in_the_north_convention(rng):
    """A_S = 180 deg - A_N (South through East is counter-clockwise) and dA_N = -dA_S."""
    a_north = rng.uniform(0, 2 * np.pi, 200)
    e = rng.uniform(0.1, 1.5, 200)
    values = dict(zip(DEFAULT_TERMS, rng.normal(0, 30, 8), strict=True))
    d_a, d_e = corrections(jnp.array([values[k] for k in DEFAULT_TERMS]), DEFAULT_TERMS, a_north, e)
    ref_a, ref_e = _readme_corrections(values, np.pi - a_north, e)
    np.testing.assert_allclose(-np.asarray(d_a), ref_a, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(np.asarray(d_e), ref_e, rtol=1e-12, atol=1e-10)


def test_eight_term_fit_reproduces_the_published_mmt_coefficients(eight_term_fit):
    result = eight_term_fit
    assert result.converged, result.message
    assert result.identifiability.identifiable
    for name, value, stderr in zip(result.names, result.value, result.stderr, strict=True):
        # measured: at most 0.0036 arcsec = 0.008 standard errors (CA)
        assert abs(value - REFERENCE[name]) < 0.05 * stderr, name
        assert abs(value - REFERENCE[name]) < 0.01, name
    np.testing.assert_allclose(result.stderr[result.names.index("AW")], 0.0859, atol=5e-4)


def test_fit_agrees_with_an_independent_linear_least_squares(run, eight_term_fit):
    problem = eight_term_fit.problem
    theta = _linear_solution(problem)
    np.testing.assert_allclose(eight_term_fit.value, theta, rtol=0, atol=1e-7)


def test_sky_rms_and_population_sd_definitions(run, eight_term_fit):
    stats = sky_stats(eight_term_fit.problem, eight_term_fit.value)
    r = eight_term_fit.residuals
    total = np.sum(r[:80] ** 2 + r[80:] ** 2)
    assert stats["n_stars"] == 80 and stats["n_terms"] == 8
    np.testing.assert_allclose(stats["sky_rms_arcsec"], np.sqrt(total / 80))
    np.testing.assert_allclose(stats["popn_sd_arcsec"], np.sqrt(total / 72))
    np.testing.assert_allclose(stats["sky_rms_arcsec"], 0.9319, atol=1e-4)
    np.testing.assert_allclose(stats["popn_sd_arcsec"], 0.9823, atol=1e-4)


def _linear_solution(problem):
    """The tpoint problem is linear in theta: one least-squares solve from zero, by numpy."""
    white = jax.jit(problem.whitened)
    jac = np.asarray(jax.jit(jax.jacfwd(white))(jnp.zeros(problem.n_params)))
    return np.linalg.lstsq(jac, -np.asarray(white(jnp.zeros(problem.n_params))), rcond=None)[0]


def _synthetic_run(run, values):
    """The MMT stars with raw angles made from the observed ones by the linear model."""
    d_a, d_e = corrections(jnp.array(list(values.values())), tuple(values), run.obs_az, run.obs_el)
    return dataclasses.replace(
        run,
        raw_az=np.mod(run.obs_az - np.asarray(d_a) * ARCSEC, 2 * np.pi),
        raw_el=run.obs_el - np.asarray(d_e) * ARCSEC,
    )


def test_every_term_is_recovered_from_noise_free_synthetic_data(run, rng):
    truth = dict(zip(DEFAULT_TERMS, rng.normal(0, 20, 8), strict=True))
    problem = tpoint_problem(_synthetic_run(run, truth))
    theta = _linear_solution(problem)
    np.testing.assert_allclose(theta, [truth[k] for k in problem.names], atol=1e-6)


def test_masked_stars_are_left_out_of_the_residuals(run):
    masked = np.zeros(run.n_obs, bool)
    masked[[3, 40]] = True
    problem = tpoint_problem(dataclasses.replace(run, masked=masked), "IA,IE")
    mask = np.asarray(problem.mask)
    assert mask.sum() == 2 * 78 and mask[3] == 0 and mask[80 + 40] == 0
    residuals = np.asarray(problem.residuals(jnp.zeros(2)))
    assert residuals[3] == 0 and residuals[80 + 3] == 0
    assert list(problem.channels[:2]) == ["az", "az"] and problem.channels[-1] == "el"


def test_term_selection_and_input_checks(run):
    assert parse_terms("ia, ie,CA") == ("IA", "IE", "CA")
    assert parse_terms(None) == DEFAULT_TERMS
    with pytest.raises(InputError, match="unknown TPOINT term"):
        parse_terms("IA,HCES")
    with pytest.raises(InputError, match="distinct"):
        parse_terms("IA,IA")
    few = dataclasses.replace(run, masked=np.arange(run.n_obs) >= 3)
    with pytest.raises(InputError, match=r"6 usable residuals \(3 stars\) for 8 terms"):
        tpoint_problem(few)
    low = dataclasses.replace(run, obs_el=np.where(np.arange(80) == 5, 0.001, run.obs_el))
    with pytest.raises(InputError, match="TX"):
        tpoint_problem(low)
    tpoint_problem(low, "IA,IE,TF")
    with pytest.raises(InputError, match="sigma_arcsec"):
        tpoint_problem(run, sigma_arcsec=0.0)


# ---------------------------------------------------------------- exact kinematic model


CHAIN_NAMES = ("az_zero", "az_tilt_x", "az_tilt_y", "el_zero", "el_tilt_y", "el_tilt_z",
               "los_collim_x", "los_collim_z")  # fmt: skip


@jax.jit
def _exact_pointing(values_arcsec, az, el):
    """The chain's exact (A, E) at raw (az, el) for the 8 chain terms (arcsec, CHAIN_NAMES)."""
    errors = {n: values_arcsec[k] * ARCSEC for k, n in enumerate(CHAIN_NAMES)}
    return readout("altaz", errors, {"az": az, "el": el})


def _chain_design(az, el):
    """The chain's on-sky offsets per arcsec of each term, by central differences of 1 arcsec.

    The exact model is odd-symmetric to third order, so the error is ~(5e-6 rad)^2.
    """
    steps = jnp.concatenate([jnp.eye(8), -jnp.eye(8)])
    a, e = jax.vmap(_exact_pointing, in_axes=(0, None, None))(steps, az, el)
    on_sky = jnp.concatenate([(a - az) / ARCSEC * jnp.cos(el), (e - el) / ARCSEC], axis=-1)
    return np.asarray(on_sky[:8] - on_sky[8:]).T / 2.0


def test_chain_terms_map_exactly_onto_tpoint_terms_at_first_order(rng):
    az, el = jnp.asarray(rng.uniform(-np.pi, np.pi, 60)), jnp.asarray(rng.uniform(0.1, 1.4, 60))
    design = _chain_design(az, el)
    tp = TPOINT_FROM_CHAIN
    for k, name in enumerate(CHAIN_NAMES):
        values = {t: tp[t].get(name, 0.0) for t in tp}
        d_a, d_e = corrections(jnp.array(list(values.values())), tuple(values), az, el)
        expected = np.concatenate([np.asarray(d_a) * np.cos(el), np.asarray(d_e)])
        np.testing.assert_allclose(design[:, k], expected, atol=1e-8, err_msg=name)


def test_from_tpoint_inverts_to_tpoint():
    back = to_tpoint(from_tpoint(REFERENCE))
    for name, value in REFERENCE.items():
        assert back[name] == pytest.approx(value, abs=1e-12)


def test_exact_and_linear_models_differ_at_second_order_on_mmt(run):
    """At the published values the two predictions differ by IA x (other term) ~ 0.006"."""
    linear = tpoint_problem(run)
    exact = altaz_kinematic_problem(run, DEFAULT_FREE + ("TF", "TX"))
    kin = from_tpoint(REFERENCE)
    r_linear = np.asarray(
        jax.jit(linear.residuals)(jnp.array([REFERENCE[n] for n in linear.names]))
    )
    r_exact = np.asarray(jax.jit(exact.residuals)(jnp.array([kin[n] for n in exact.names])))
    difference = np.max(np.abs(r_exact - r_linear))
    # second order: IA (5.9e-3 rad) x the other terms (~5e-5 rad) x tan E (< 10): < 0.05"
    assert 1e-4 < difference < 0.02


def test_linearisation_error_scales_with_the_square_of_the_terms(run):
    """Synthetic: exact pointing from the chain, fitted by the linear terms: error ~ scale^2."""
    base = from_tpoint({k: 40.0 * (-1) ** i for i, k in enumerate(TPOINT_FROM_CHAIN)})
    errors = []
    for scale in (1.0, 2.0):
        chain = {n: scale * base.get(n, 0.0) for n in CHAIN_NAMES}
        a, e = _exact_pointing(jnp.array(list(chain.values())), run.raw_az, run.raw_el)
        synthetic = dataclasses.replace(run, obs_az=np.mod(np.asarray(a), 2 * np.pi),
                                        obs_el=np.asarray(e))  # fmt: skip
        values = to_tpoint(chain)
        linear = tpoint_problem(synthetic, tuple(TPOINT_FROM_CHAIN))
        residual = jax.jit(linear.residuals)(jnp.array([values[n] for n in linear.names]))
        errors.append(float(np.max(np.abs(np.asarray(residual)))))
    assert 3.5 < errors[1] / errors[0] < 4.5, errors


def test_kinematic_problem_checks_its_free_set(run):
    assert altaz_kinematic_problem(run).names == DEFAULT_FREE
    assert altaz_kinematic_problem(run).model == "kinematic"
    with pytest.raises(InputError, match="unknown terms"):
        altaz_kinematic_problem(run, ["az_zero", "IA"])


@pytest.mark.slow
def test_kinematic_fit_on_mmt_matches_the_published_tpoint_fit(run, eight_term_fit):
    result = fit(altaz_kinematic_problem(run, DEFAULT_FREE + ("TF", "TX")))
    assert result.converged and result.identifiability.identifiable
    mapped = to_tpoint(result.by_name)
    linear = dict(zip(eight_term_fit.names, eight_term_fit.value, strict=True))
    for name, value in REFERENCE.items():
        # measured: exact model within 0.0009" of the published values, linear within 0.0036"
        assert abs(mapped[name] - value) < 0.002, name
        assert abs(mapped[name] - linear[name]) < 0.01, name


# ---------------------------------------------------------------- reports


def test_coefficient_table_and_stats_markdown(eight_term_fit):
    r = eight_term_fit
    table = coefficient_table(r.names, r.value, r.stderr)
    lines = table.splitlines()
    assert lines[0].startswith("| # | term | value (arcsec) | sigma (arcsec)")
    assert len(lines) == 2 + 8
    assert "| 1 | IA | +1209.2638 | 0.9323 |" in lines[2]
    assert "n/a" in coefficient_table(["IA"], [1.0], None)
    text = stats_markdown(sky_stats(r.problem, r.value))
    assert "Sky RMS = 0.932 arcsec" in text and "Popn SD = 0.982 arcsec" in text


def test_outlier_candidates_find_a_displaced_star(run, eight_term_fit):
    r = eight_term_fit.residuals.copy()
    r[17] += 10.0
    candidates = flag_outliers(r[:80], r[80:], 0.98, 3.0, lines=run.lines)
    assert [c["index"] for c in candidates] == [17]
    assert candidates[0]["line"] == int(run.lines[17]) and candidates[0]["in_sd"] > 3
    assert "line 38" in outliers_markdown(candidates)
    assert "No star" in outliers_markdown(flag_outliers(r[:80] * 0, r[80:] * 0, 0.98, 3.0))


def test_sky_plot_writes_an_svg(tmp_path, run, eight_term_fit):
    before = eight_term_fit.problem.residuals(jnp.zeros(8))
    after = eight_term_fit.residuals
    path = plot_sky_residuals(
        run.obs_az,
        run.obs_el,
        {"before fit": (before[:80], before[80:]), "after fit": (after[:80], after[80:])},
        tmp_path / "sky.svg",
        masked=np.arange(80) == 0,
    )
    assert path.read_text(encoding="utf-8").startswith("<svg ")
    assert path.read_text(encoding="utf-8").count('class="arrow"') == 2 * 79 + 2  # and keys


# ---------------------------------------------------------------- physical sign of AN, AW


def _tilted_mount_run(rng, axis: str, tilt_arcsec: float, n: int = 120):
    """Stars seen by a perfect alt-az mount whose azimuth axis is tilted, by numpy alone.

    Frame x = East, y = North, z = up. ``axis="north"``: the mount's pole (the top of its
    azimuth axis) leans toward North by ``tilt``; ``"west"``: toward West. The raw
    (encoder) angles are drawn, azimuth from North through East; the true position is
    the encoder direction carried by the tilt.
    """
    a_raw, e_raw = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.2, 1.3, n)
    t = tilt_arcsec * ARCSEC
    c, s = np.cos(t), np.sin(t)
    tilt = {"north": np.array([[1, 0, 0], [0, c, s], [0, -s, c]]),
            "west": np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])}[axis]  # fmt: skip
    pole = tilt @ np.array([0.0, 0.0, 1.0])
    assert (pole[1] if axis == "north" else -pole[0]) > 0  # leans the way it says
    d = tilt @ np.stack([np.cos(e_raw) * np.sin(a_raw), np.cos(e_raw) * np.cos(a_raw),
                         np.sin(e_raw)])  # fmt: skip
    a_true, e_true = np.mod(np.arctan2(d[0], d[1]), 2 * np.pi), np.arcsin(d[2])
    from isp_jax.io import PointingRun

    return PointingRun(obs_az=a_true, obs_el=e_true, raw_az=a_raw, raw_el=e_raw,
                       masked=np.zeros(n, bool), site={"latitude_deg": 31.7})  # fmt: skip


@pytest.mark.parametrize("axis,term,sign", [("north", "AN", -1.0), ("west", "AW", 1.0)])
def test_azimuth_axis_tilt_signs_against_tpoints_definitions(rng, axis, term, sign):
    """TPOINT (tptPterms, P. T. Wallace; TheSkyX appendix L): "If AN is positive, the pole
    of the mounting is north of the zenith"; AW positive: west of the zenith.

    With the README's formulas (South-based, true = raw + d), now read with the true
    azimuth, a pole leaning West gives AW = +tilt as TPOINT says, but a pole leaning
    North gives AN = -tilt: the opposite of TPOINT's definition. (Wallace's own
    S = 0, E = 90 formulas have +AN sin A tan E, +AN cos A, +IA, +CA sec E, +NPAE tan E:
    the README's with A and dA mirrored.) The kinematic chain agrees with the linear
    terms on the same stars, so its tilts carry the same signs.
    """
    run = _tilted_mount_run(rng, axis, 30.0)
    linear = fit(tpoint_problem(run, "IA,IE,CA,NPAE,AN,AW"))
    values = linear.by_name
    assert values[term] == pytest.approx(sign * 30.0, abs=0.01)
    others = [abs(v) for k, v in values.items() if k != term]
    assert max(others) < 0.01, values
    chain = to_tpoint(fit(altaz_kinematic_problem(run)).by_name)
    assert chain[term] == pytest.approx(values[term], abs=0.01)


def test_inseparable_tpoint_terms_are_not_trusted_and_written(tmp_path, capsys):
    """Regression: HECE acts like -TF; the fit was written with an infinite LOO score and the
    JSON writer raised (a traceback). Now: exit 3, the verdict names the pair, fit.json valid."""
    import json

    from isp_jax.cli import main

    out = tmp_path / "fit"
    code = main([
        "fit", str(MMT), "--terms", "IA,IE,CA,NPAE,AN,AW,TF,TX,HECE", "--out", str(out),
    ])  # fmt: skip
    assert code == 3 and "Traceback" not in capsys.readouterr().err
    fit = json.loads((out / "fit.json").read_text())
    assert fit["verdict"]["trusted"] is False
    assert "HECE + TF cannot be separated" in " ".join(fit["verdict"]["reasons"])
