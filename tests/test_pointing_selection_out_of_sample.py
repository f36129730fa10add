"""``--terms auto`` judged out of sample on the real 18-star AuxTel run of 2020-02-19:
the stopping rule that accounts for the selection, the nested LOO in fit.json, the verdict."""

import json
from pathlib import Path

import numpy as np

from isp_jax.cli import main
from isp_jax.io import read_tpoint
from isp_jax.selection.auto import worse_than_standard
from isp_jax.selection.selection import nested_loo_rms, out_of_sample, select_terms

RUN = Path(__file__).parent / "data" / "auxtel_20200219.dat"


def test_a_small_run_keeps_few_terms_and_is_judged_by_nested_loo():
    run = read_tpoint(RUN)
    chosen = out_of_sample(run, select_terms(run))
    # at most a third of the 18 stars; the previous rule reached its cap of 12 terms
    assert len(chosen.names) <= 6 and chosen.names[:2] == ("IA", "IE")
    # measured: own LOO 22.08, nested 32.35, the eight standard terms' LOO 28.62
    np.testing.assert_allclose(
        [chosen.loo_rms_arcsec, chosen.nested_loo_rms_arcsec, chosen.standard_loo_rms_arcsec],
        [22.08, 32.35, 28.62], atol=0.01,
    )  # fmt: skip
    assert chosen.nested_loo_rms_arcsec > chosen.loo_rms_arcsec  # the own LOO is optimistic
    # worse than the standard terms, but within noise: the same stars' squared errors
    # +228 +- 181 arcsec^2 apart (paired t 1.26, one-sided p 0.11): no verdict reason
    paired = chosen.paired()
    np.testing.assert_allclose([paired["paired_difference_arcsec2"],
                                paired["paired_difference_se_arcsec2"]], [227.5, 180.9],
                               atol=0.1)  # fmt: skip
    assert worse_than_standard(chosen) is None
    # the previous rule: one standard error for every candidate, a third of the residuals
    old = nested_loo_rms(run, harmonic_threshold_se=1.0, max_terms=12)
    assert old > 50.0  # measured 55.3 (the issue: 55)


def test_fit_json_report_and_terminal_carry_both_figures_and_the_verdict(tmp_path, capsys):
    out = tmp_path / "auto"
    assert main(["fit", str(RUN), "--terms", "stepwise", "--out", str(out)]) == 0
    fit = json.loads((out / "fit.json").read_text())
    assert fit["nested_loo_rms_arcsec"] > fit["standard_loo_rms_arcsec"] > fit["loo_rms_arcsec"]
    # worse within noise (the paired test): trusted, and a note says so with the numbers
    assert fit["verdict"]["trusted"] and not fit["worse_beyond_noise"]
    assert len(fit["nested_loo_errors_arcsec2"]) == len(fit["standard_loo_errors_arcsec2"]) == 18
    report = (out / "report.md").read_text()
    assert "nested LOO" in report and f"{fit['nested_loo_rms_arcsec']:.4f}" in report
    printed = capsys.readouterr().out
    assert "out of sample: the selection redone without each star predicts it to" in printed
    assert "only within noise" in printed and "paired t = 1.26" in printed
