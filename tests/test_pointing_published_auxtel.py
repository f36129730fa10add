"""TPOINT models of real Rubin AuxTel runs, refitted: coefficients, sigmas, RMS, FAUTO's LOO.

The runs, the ``.mod`` files and the technote's fit listings are in ``tests/data``
(``README-auxtel.md`` gives their sources). TPOINT's ``TX10`` is fitted as ``TX``
(README-auxtel.md: every star is above 17 deg, and the fits below reproduce it).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from isp_jax import fit
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod
from isp_jax.pointing import sky_stats, tpoint_problem
from isp_jax.selection.selection import design, loo_rms, select_terms

DATA = Path(__file__).parent / "data"
RUN_0125 = DATA / "auxtel_20200125.dat"
RUN_0314 = DATA / "auxtel_20200314.dat"
RUN_0406 = DATA / "auxtel_20220406.dat"

#: TSTN-014's automatic (fauto) model of the 2020-03-14 run, IE and CA held at 0:
#: value, sigma (arcsec)
FAUTO_0314 = {
    "IA": (-269.50, 2.568), "HACA2": (-11.89, 1.982), "HASA7": (-12.28, 1.970),
    "HESACE": (-11.55, 2.696), "HESA2": (2.85, 1.291), "HESA3": (-2.53, 1.116),
    "HESE": (-223.21, 17.816), "HESE5": (-239.98, 85.831), "HESE7": (-191.78, 55.371),
    "HECE7": (-228.10, 108.508), "HESE8": (136.23, 62.538), "HECE8": (-46.32, 19.075),
    "NPAE": (-50.97, 3.614), "HSCA5CE8": (-6.81, 2.001), "HSSA6CE6": (-4.86, 1.929),
    "HSCE3": (-7.39, 2.839), "HSSE8": (-5.49, 1.406), "HSCE8": (-5.82, 1.368),
    "AN": (44.26, 1.130), "AW": (69.89, 1.428), "TF": (491.27, 131.179),
    "TX": (-126.69, 50.740),
}  # fmt: skip
#: the elevation terms TPOINT itself could not separate ("TX10 and TF cannot reliably be
#: distinguished"): each correlated with another at |r| 0.85 to 0.999, sigmas 18 to 131"
FLEXURE_GROUP = {"HESE", "HESE5", "HESE7", "HECE7", "HESE8", "TF", "TX"}
#: TSTN-014's six-term model of the 2022-04-06 run: value, sigma; sky RMS 3.14, popn SD 3.33
SIX_0406 = {
    "IA": (-292.01, 2.167), "IE": (-213.05, 0.909), "AN": (39.16, 0.504),
    "AW": (70.89, 0.498), "TX": (-6.86, 0.723), "CA": (90.93, 1.519),
}  # fmt: skip


def _tpoint_sigma(result, n_stars):
    """TPOINT's sigma: ours scaled from chi^2/(2n - m) to the sky RMS^2, chi^2/n (measured)."""
    m = len(result.names)
    return np.asarray(result.stderr) * np.sqrt((2 * n_stars - m) / n_stars)


def _terms_of(model):
    """The ``--terms`` text of a ``.mod`` model: ``=`` for held terms, TX10 fitted as TX."""
    names = ["TX" if n == "TX10" else n for n in model.names]
    return ",".join(("=" if f else "") + n for n, f in zip(names, model.fixed, strict=True))


def _refit(run, model):
    result = fit(tpoint_problem(run, _terms_of(model)))
    assert result.converged, result.message
    rows = zip(model.names, model.values, model.sigmas, model.fixed, strict=True)
    free = [(n, v, s) for n, v, s, f in rows if not f]
    return result, np.array([v for _, v, _ in free]), np.array([s for _, _, s in free])


@pytest.mark.parametrize(
    "mod", ["auxtel_20200125_manual_try1.mod", "auxtel_20200125_manual_same_coeff_as_before.mod"]
)
def test_the_manual_models_of_2020_01_25_are_reproduced(mod):
    run, model = read_tpoint(RUN_0125), read_mod(DATA / mod)
    assert model.n_obs == run.n_obs == 17
    result, values, sigmas = _refit(run, model)
    # measured: at most 0.034 sigma (NPAE of the six-term model, 0.35 arcsec)
    np.testing.assert_array_less(np.abs(result.value - values), 0.05 * sigmas)
    np.testing.assert_allclose(_tpoint_sigma(result, 17), sigmas, rtol=0.01)
    stats = sky_stats(result.problem, result.value)
    np.testing.assert_allclose(stats["sky_rms_arcsec"], model.rms_arcsec, atol=0.02)


def test_the_fauto_model_of_2020_01_25_is_its_fit_without_the_first_star():
    run, model = read_tpoint(RUN_0125), read_mod(DATA / "auxtel_20200125_fauto.mod")
    assert model.n_obs == 16 and model.fixed == (False,) * 3 + (True,) + (False,) * 4
    first_out = dataclasses.replace(run, masked=np.arange(17) == 0)
    result, values, sigmas = _refit(first_out, model)
    # measured: at most 0.011 sigma; sky RMS 12.517 against the T record's 12.534
    np.testing.assert_array_less(np.abs(result.value - values), 0.03 * sigmas)
    np.testing.assert_allclose(_tpoint_sigma(result, 16), sigmas, rtol=0.01)
    stats = sky_stats(result.problem, result.value)
    np.testing.assert_allclose(stats["sky_rms_arcsec"], model.rms_arcsec, atol=0.03)
    for k in range(1, 17):  # leaving out any other star misses by more than 1 sigma
        matrix, target = design(dataclasses.replace(run, masked=np.arange(17) == k), result.names)
        theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
        assert np.max(np.abs(theta - values) / sigmas) > 1.0, k


def test_the_six_term_model_of_2022_04_06_is_reproduced():
    run = read_tpoint(RUN_0406)
    result = fit(tpoint_problem(run, ",".join(SIX_0406)))
    assert result.converged and run.n_used == 54
    values, sigmas = (np.array([SIX_0406[n][k] for n in result.names]) for k in (0, 1))
    # published to 0.01 arcsec; measured: at most 0.035 sigma (IE, 0.03 arcsec)
    np.testing.assert_array_less(np.abs(result.value - values), 0.05 * sigmas)
    np.testing.assert_allclose(_tpoint_sigma(result, 54), sigmas, rtol=0.01)
    stats = sky_stats(result.problem, result.value)
    np.testing.assert_allclose(stats["sky_rms_arcsec"], 3.14, atol=0.005)
    np.testing.assert_allclose(stats["popn_sd_arcsec"], 3.33, atol=0.005)


def test_tpoints_automatic_model_with_harmonics_of_2020_03_14_is_reproduced():
    """22 terms, 14 of them harmonics (HACA2, HESACE, HSCA5CE8, ...): the harmonics' convention."""
    run = read_tpoint(RUN_0314)
    result = fit(tpoint_problem(run, "=IE,=CA," + ",".join(FAUTO_0314)))
    assert result.converged and run.n_used == 44
    for name, value, sigma in zip(result.names, result.value, _tpoint_sigma(result, 44),
                                  strict=True):  # fmt: skip
        pub, pub_sigma = FAUTO_0314[name]
        # measured: the flexure group within 0.38 sigma, every other term within 0.18
        limit = 0.45 if name in FLEXURE_GROUP else 0.25
        assert abs(value - pub) < limit * pub_sigma, (name, value, pub)
        assert np.sign(value) == np.sign(pub), name
        if name not in FLEXURE_GROUP:
            np.testing.assert_allclose(sigma, pub_sigma, rtol=0.12, err_msg=name)
    stats = sky_stats(result.problem, result.value)
    np.testing.assert_allclose(stats["sky_rms_arcsec"], 5.46, atol=0.05)
    np.testing.assert_allclose(stats["popn_sd_arcsec"], 7.72, atol=0.07)


def _fauto_free_terms(model):
    return ["TX" if n == "TX10" else n for n, f in zip(model.names, model.fixed, strict=True)
            if not f]  # fmt: skip


def test_auto_selection_is_judged_out_of_sample_on_2020_01_25():
    """FAUTO's 16 stars: TPOINT's term list has LOO 16.75 (itself chosen on these stars);
    ours keeps five standard terms, its own LOO 21.41 and, the selection redone without each
    star, 24.43, worse than the standard terms' 17.05: the verdict says so (auto.py)."""
    from isp_jax.selection.auto import worse_than_standard
    from isp_jax.selection.selection import out_of_sample

    model = read_mod(DATA / "auxtel_20200125_fauto.mod")
    run = dataclasses.replace(read_tpoint(RUN_0125), masked=np.arange(17) == 0)
    np.testing.assert_allclose(loo_rms(*design(run, _fauto_free_terms(model))), 16.75, atol=0.01)
    chosen = out_of_sample(run, select_terms(run))
    assert chosen.names == ("IA", "IE", "AW", "AN", "NPAE") and chosen.n_candidates == 858
    np.testing.assert_allclose(
        [chosen.loo_rms_arcsec, chosen.nested_loo_rms_arcsec, chosen.standard_loo_rms_arcsec],
        [21.41, 24.43, 17.05], atol=0.01,
    )  # fmt: skip
    assert "worse out of sample" in worse_than_standard(chosen)


@pytest.mark.slow
def test_auto_selection_beats_the_standard_terms_out_of_sample_on_2020_03_14():
    """44 stars: nested LOO 15.57 against the standard terms' 20.16 (TPOINT's 22-term FAUTO
    list: own LOO 7.38, chosen on these stars); the previous rule (one SE for every
    candidate, no harmonic correction, cap 29 terms) 17.2."""
    from isp_jax.selection.auto import worse_than_standard
    from isp_jax.selection.selection import out_of_sample

    run = read_tpoint(RUN_0314)
    np.testing.assert_allclose(loo_rms(*design(run, list(FAUTO_0314))), 7.38, atol=0.01)
    chosen = out_of_sample(run, select_terms(run))
    assert chosen.nested_loo_rms_arcsec < chosen.standard_loo_rms_arcsec
    np.testing.assert_allclose(chosen.nested_loo_rms_arcsec, 15.57, atol=0.01)
    assert worse_than_standard(chosen) is None


def test_tpoints_t_record_is_read_without_a_popn_sd():
    """Its two numbers after the RMS are 0 in every file here and are not the popn SD."""
    model = read_mod(DATA / "auxtel_20200125_fauto.mod")
    assert (model.n_obs, model.rms_arcsec) == (16, 12.5338) and np.isnan(model.popn_sd_arcsec)
