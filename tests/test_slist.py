"""TPOINT's SLIST, sorted (isp_jax.report.pointing.worst_stars): the worst stars of a real
run (the MMT run of 2021-08-21) in fit.json, the report and the terminal, against the
residuals.csv written beside them."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.cli import main
from isp_jax.report.pointing import SLIST_REPORT, coefficient_table, slist_markdown
from isp_jax.workflows.fit_json import SLIST_JSON, worst_stars

MMT_RUN = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"


def test_worst_stars_sorts_the_fitted_stars_by_their_on_sky_residual():
    from types import SimpleNamespace

    run = SimpleNamespace(masked=np.array([False, True, False, False]), n_obs=4,
                          lines=np.array([10, 11, 12, 14]), obs_az=np.radians([0, 90, 180, 270]),
                          obs_el=np.radians([30, 40, 50, 60]))  # fmt: skip
    stars = worst_stars(run, np.array([3.0, 9.0, -1.0, 0.5]), np.array([4.0, 9.0, 0.0, -6.0]))
    assert [s["line"] for s in stars] == [14, 10, 12]  # the masked star 2 is left out
    np.testing.assert_allclose([s["dr_arcsec"] for s in stars], [np.hypot(0.5, 6), 5.0, 1.0])
    assert stars[0]["x_deg"] == pytest.approx(270.0) and stars[0]["star"] == 4
    table = slist_markdown(stars, ("hour angle", "declination"), n=2).splitlines()
    assert "dH cos D (arcsec)" in table[2] and len(table) == 4 + 2


@pytest.fixture(scope="module")
def mmt(tmp_path_factory):
    out = tmp_path_factory.mktemp("slist") / "fit"
    return out, main(["fit", str(MMT_RUN), "--mask", "21", "--out", str(out)])


@pytest.mark.slow
def test_the_worst_stars_are_the_largest_residuals_of_residuals_csv(mmt, capsys):
    out, code = mmt
    assert code == 0
    with (out / "residuals.csv").open() as handle:
        rows = [r for r in csv.DictReader(handle) if r["flagged"] == "false"]
    d_r = np.array([np.hypot(float(r["residual_az_sky_arcsec"]), float(r["residual_el_arcsec"]))
                    for r in rows])  # fmt: skip
    order = np.argsort(-d_r)
    worst = json.loads((out / "fit.json").read_text())["worst_stars"]
    assert len(worst) == SLIST_JSON
    assert [s["line"] for s in worst] == [int(rows[i]["line"]) for i in order[:SLIST_JSON]]
    np.testing.assert_allclose([s["dr_arcsec"] for s in worst], d_r[order[:SLIST_JSON]],
                               atol=1e-5)  # fmt: skip
    assert 21 not in [s["star"] for s in worst]  # the masked star is not listed
    report = (out / "report.md").read_text()
    table = report.split("## Worst stars", 1)[1].split("\n\n", 2)[1].splitlines()
    assert len(table) == 2 + SLIST_REPORT
    assert table[2].startswith(f"| {worst[0]['star']} | {worst[0]['line']} |")


@pytest.mark.slow
def test_the_terminal_names_the_worst_stars_with_their_lines(mmt, capsys):
    out, _ = mmt
    fit_json = json.loads((out / "fit.json").read_text())
    from isp_jax.report.summary import fit_summary

    notes = fit_summary(fit_json, out)["notes"]
    line = next(n for n in notes if n.startswith("worst stars (SLIST"))
    first = fit_json["worst_stars"][0]
    assert f"star {first['star']} (line {first['line']}) {first['dr_arcsec']:.2f}" in line


def test_the_coefficient_table_names_both_sigma_conventions():
    table = coefficient_table(["IA", "IE"], [1.0, 2.0], [0.5, 0.25], tpoint=[0.69, 0.345])
    head, _, first, second = table.splitlines()
    assert "| sigma (arcsec) | TPOINT sigma (arcsec) |" in head
    assert first.startswith("| 1 | IA | +1.0000 | 0.5000 | 0.6900 |")
    assert second.startswith("| 2 | IE | +2.0000 | 0.2500 | 0.3450 |")


@pytest.mark.slow
def test_the_report_and_terminal_give_the_mod_files_sigmas_beside_ours(mmt):
    """The report's TPOINT column is model.mod's sigmas; the terminal names the factor."""
    from isp_jax.io.modfile import read_mod
    from isp_jax.report.summary import fit_summary

    out, _ = mmt
    mod = read_mod(out / "model.mod")
    report = (out / "report.md").read_text()
    rows = [line.split("|") for line in report.splitlines() if line.startswith("| 1 | IA |")]
    assert float(rows[0][5]) == pytest.approx(mod.sigmas[mod.names.index("IA")], abs=1e-4)
    fit_json = json.loads((out / "fit.json").read_text())
    ours = fit_json["parameters"]["IA"]["stderr"]
    assert fit_json["tpoint_sigma_factor"] * ours == pytest.approx(float(rows[0][5]), abs=1e-4)
    notes = fit_summary(fit_json, out)["notes"]
    assert any("TPOINT's sigmas (model.mod" in n for n in notes)
