"""``isp-jax fit A.dat B.dat ...``: one model of several real MMT nights, shared terms and
IA, IE per night (``--per-night``)."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.apply import load_model
from isp_jax.cli import main
from isp_jax.data import load_input
from isp_jax.selection.nights import fit_pooled

DATA = Path(__file__).parent / "data"
MMT = sorted(DATA.glob("mmt_raw_*.dat"))


def test_fit_of_several_nights_writes_shared_and_per_night_terms(tmp_path):
    out = tmp_path / "nights"
    assert main(["fit", *map(str, MMT[:3]), "--out", str(out)]) == 0
    result = json.loads((out / "fit.json").read_text())
    pooled = fit_pooled([load_input(p, None, setup="altaz") for p in MMT[:3]])
    assert result["per_night_terms"] == ["IA", "IE"] and len(result["nights"]) == 3
    for name, value in zip(pooled.shared, pooled.shared_values, strict=True):
        assert abs(result["shared_terms"][name]["value"] - value) < 1e-9
    for k, night in enumerate(result["nights"]):
        np.testing.assert_allclose([night["terms"][n]["value"] for n in ("IA", "IE")],
                                   pooled.night_values[k], atol=1e-9)  # fmt: skip
        model = load_model(out / night["model_file"])  # each night's whole model, TPOINT's file
        assert model.names[-2:] == ("IA", "IE") and len(model.names) == 8
        # and as model.json, with its covariance: the pooled fit's, shared then the night's
        saved = load_model(out / night["model_json"])
        assert saved.names == model.names
        np.testing.assert_allclose(saved.values, model.values, atol=1e-4)
        np.testing.assert_allclose(np.sqrt(np.diag(saved.covariance))[-2:],
                                   pooled.night_stderr[k], rtol=1e-9)  # fmt: skip
        assert saved.noise["sigma_arcsec"] == pytest.approx(pooled.sigma_arcsec)
    assert result["verdict"]["trusted"]
    # a report with the standard errors; the terminal shows them too
    report = (out / "report.md").read_text()
    shared = result["shared_terms"]["NPAE"]
    assert f"| NPAE | {shared['value']:+.4f} | {shared['stderr']:.4f} |" in report
    assert (out / "report.html").read_text().count("<table>") == 2


def test_per_night_takes_any_list_and_single_night_options_exit_2(tmp_path):
    out = tmp_path / "nights"
    assert main(["fit", *map(str, MMT[:2]), "--per-night", "IA,IE,AW", "--out", str(out)]) == 0
    result = json.loads((out / "fit.json").read_text())
    assert result["per_night_terms"] == ["IA", "IE", "AW"] and "AW" not in result["shared_terms"]
    for argv in (["--terms", "auto"], ["--fix", "NPAE=1"], ["--model", "kinematic"]):
        assert main(["fit", *map(str, MMT[:2]), *argv, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
