"""isp-jax fit on a TPOINT run: model.mod, --terms auto, --reject, --mask, the report's plots."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from isp_jax.cli import main
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod

MMT = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"


def test_fit_auto_with_mask_and_reject_writes_mod_selection_and_plots(tmp_path):
    line = int(read_tpoint(MMT).lines[5])
    out = tmp_path / "out"
    code = main(["fit", str(MMT), "--terms", "stepwise:IA,IE", "--harmonic-order", "2",
                 "--reject", "2.5", "--mask", str(line), "--out", str(out)])  # fmt: skip
    assert code == 0
    fit = json.loads((out / "fit.json").read_text())
    assert (
        fit["selected_terms"][:2] == ["IA", "IE"] and fit["selection_path"][0]["action"] == "base"
    )
    assert fit["loo_rms_arcsec"] > fit["sky_rms_arcsec"] > 0
    rejected = [s["line"] for s in fit["rejected"]["stars"]]
    assert fit["n_stars"] == 79 - len(rejected) and line not in rejected
    model = read_mod(out / "model.mod")
    assert list(model.names) == fit["selected_terms"] == list(fit["parameters"])
    for name, value in zip(model.names, model.values, strict=True):
        assert abs(value - fit["parameters"][name]["value"]) < 1e-4
    report = (out / "report.md").read_text()
    assert "Term selection" in report and "Rejected stars" in report and "model.mod" in report
    assert f"over {fit['selection_n_candidates']} candidates" in report
    assert "harmonics up to multiple 2 and two-factor products" in report
    assert "by more than 1 paired standard error" in report
    for svg in ("residuals_vs_axes.svg", "residual_histogram.svg", "sky_residuals.svg"):
        assert ET.parse(out / svg).getroot().tag == "{http://www.w3.org/2000/svg}svg"
