"""``isp-jax fit --terms smooth|fdr`` on the real runs: the model written, applied and read back
as TPOINT terms, its out-of-sample record, held terms' LOO, and ``--reject``'s comparisons
on the same stars."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.apply import load_model
from isp_jax.apply.residuals import evaluate
from isp_jax.cli import main
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod
from isp_jax.selection import choice
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"


def brute_loo(matrix, target):
    """Leave-one-star-out RMS by refitting without each star (numpy)."""
    n = target.size // 2
    errors = []
    for i in range(n):
        keep = np.ones(2 * n, bool)
        keep[[i, n + i]] = False
        theta = np.linalg.lstsq(matrix[keep], target[keep], rcond=None)[0]
        left = target[[i, n + i]] - matrix[[i, n + i]] @ theta
        errors.append(left @ left)
    return np.sqrt(np.mean(errors))


@pytest.mark.slow
def test_a_held_term_keeps_the_loo_figure(tmp_path):
    run_path = DATA / "auxtel_20200125.dat"
    out = tmp_path / "held"
    code = main(["fit", str(run_path), "--terms", "IA,IE,CA,AN,AW,TF,TX,=NPAE", "--quiet",
                 "--out", str(out)])  # fmt: skip
    assert code in (0, 3)
    fit = json.loads((out / "fit.json").read_text())
    matrix, target = design(read_tpoint(run_path), ["IA", "IE", "CA", "AN", "AW", "TF", "TX"])
    np.testing.assert_allclose(fit["loo_rms_arcsec"], brute_loo(matrix, target), rtol=1e-8)


@pytest.mark.slow
def test_smooth_model_is_written_as_tpoint_terms_and_applies_like_any_model(tmp_path):
    run_path = DATA / "auxtel_20200125.dat"
    out = tmp_path / "smooth"
    code = main(["fit", str(run_path), "--terms", "smooth", "--quiet", "--out", str(out)])
    assert code in (0, 3)
    fit = json.loads((out / "fit.json").read_text())
    record = fit["sky_model"]
    assert record["method"] == record["chosen"] == "smooth" and record["smooth"]["shrunk"]
    assert record["standard_loo_rms_arcsec"] == pytest.approx(20.64, abs=0.01)  # exact LOO
    assert 0 < record["smooth"]["effective_terms"] < 2 * fit["n_stars"]
    report = (out / "report.md").read_text()
    assert "shrunk toward 0" in report and "sky_harmonics.svg" in report
    assert f"{record['nested_loo_rms_arcsec']:.4f}" in report
    # the sky model's posterior at the stars, computed independently of the fit
    run = read_tpoint(run_path)
    data = choice.run_data(run)
    predict, info = choice.fit_smooth(data, np.arange(data.n_stars))
    expected = data.y - predict(np.arange(data.n_stars))
    n = data.n_stars
    mod = read_mod(out / "model.mod")
    assert sum(name.startswith("H") for name in mod.names) == record["smooth"]["n_harmonics"]
    for path, tol in ((out / "model.json", 1e-6), (out / "model.mod", 0.05)):
        residuals = evaluate(load_model(path), run).residuals
        got = np.concatenate([residuals[:n], residuals[n : 2 * n]])
        np.testing.assert_allclose(got, expected, atol=tol)


@pytest.mark.slow
def test_auto_writes_the_model_it_scored(tmp_path):
    # 2020-02-19 (18 stars): REML's test finds harmonics (p < 0.05: the sky model's weight
    # 1); the written model predicts the stars as fit_auto does
    run_path = DATA / "auxtel_20200219.dat"
    out = tmp_path / "auto"
    code = main(["fit", str(run_path), "--terms", "auto", "--quiet", "--out", str(out)])
    assert code in (0, 3)
    record = json.loads((out / "fit.json").read_text())["sky_model"]
    assert record["method"] == "auto" and record["chosen"] == "smooth"
    run = read_tpoint(run_path)
    data = choice.run_data(run)
    stars = np.arange(data.n_stars)
    predict, info = choice.fit_auto(data, stars)
    assert record["smooth_weight"] == pytest.approx(info["weight"], rel=1e-12)
    assert info["weight"] == 1 and record["structure_test"]["p_value"] < 0.05
    expected = data.y - predict(stars)
    n = data.n_stars
    residuals = evaluate(load_model(out / "model.json"), run).residuals
    np.testing.assert_allclose(np.concatenate([residuals[:n], residuals[n : 2 * n]]), expected,
                               atol=1e-6)  # fmt: skip
    assert "the sky model's weight 1.000" in (out / "report.md").read_text()
    # model.json carries the standard terms without the harmonics (numpy least squares on
    # the same stars), which a refresh scales the sky model toward
    without = json.loads((out / "model.json").read_text())["statistics"][
        "standard_terms_without_harmonics"]  # fmt: skip
    x = data.matrix(data.standard, stars)
    np.testing.assert_allclose([without[n] for n in data.standard],
                               np.linalg.lstsq(x, data.y, rcond=None)[0], atol=1e-9)  # fmt: skip
    assert load_model(out / "model.json").statistics["standard_terms_without_harmonics"]


@pytest.mark.slow
def test_reject_compares_the_method_with_the_standard_terms_on_the_kept_stars(tmp_path):
    run_path = DATA / "auxtel_20220406.dat"
    out = tmp_path / "fdr"
    main(["fit", str(run_path), "--terms", "fdr", "--reject", "3", "--quiet", "--out", str(out)])
    fit = json.loads((out / "fit.json").read_text())
    lines = [s["line"] for s in fit["rejected"]["stars"]]
    assert lines  # the star of data line 14 at least
    run = read_tpoint(run_path)
    kept = ~np.isin(run.lines, lines)
    run.masked[~kept] = True
    matrix, target = design(run, ["IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX"])
    np.testing.assert_allclose(fit["sky_model"]["standard_loo_rms_arcsec"],
                               brute_loo(matrix, target), rtol=1e-8)  # fmt: skip
    assert fit["n_stars"] == int(kept.sum())
