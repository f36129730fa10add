"""``apply`` as a check: the report with before/after statistics, and the drift of each term
between two calibrations with a recalibration verdict (``compare``, ``apply --baseline``)."""

import json

import numpy as np
import pytest

from isp_jax import build_problem, fit
from isp_jax.apply.drift import LEVEL, compare
from isp_jax.apply.model import CalibrationModel
from isp_jax.cli import main
from isp_jax.data import write_grid
from isp_jax.models.setups import load_setup
from isp_jax.simulate import simulate_grid

TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0,
         "platform_az_tilt_x": 90.0}  # fmt: skip


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    """Three calibrations of the paper grid: two of one gimbal (new noise), one after the
    elevation axis's non-orthogonality moved by 20 arcsec."""
    folder = tmp_path_factory.mktemp("drift")
    moved = TRUTH | {"platform_el_tilt_y": 170.0}
    for name, truth, seed in (("first", TRUTH, 1), ("again", TRUTH, 2), ("moved", moved, 3)):
        grid = simulate_grid(truth_arcsec=truth, noise_arcsec=2.0, seed=seed)
        write_grid(folder / f"{name}.csv", grid)
        CalibrationModel.from_fit(fit(build_problem(grid))).save(folder / f"{name}.json")
    return folder


def _model(values, cov):
    return CalibrationModel(kind="kinematic", setup=load_setup("paper"),
                            names=("ac_zero_az", "ac_zero_el", "mount_x"), values=values,
                            covariance=cov)  # fmt: skip


def test_chi2_is_the_mahalanobis_distance_and_false_alarms_are_at_the_level():
    """d' (Ca + Cb)^-1 d by an explicit inverse; and under no drift (d drawn from
    N(0, Ca + Cb)) the verdict says recalibrate in LEVEL of 4000 cases (binomial 4 sd)."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3))
    ca, cb = a @ a.T + np.eye(3), np.diag([0.5, 2.0, 1.0])
    base = _model([1.0, 2.0, 3.0], ca)
    drift = compare(base, _model([2.0, 0.0, 4.0], cb))
    d = np.array([1.0, -2.0, 1.0])
    assert drift.chi2 == pytest.approx(d @ np.linalg.inv(ca + cb) @ d, rel=1e-10)
    assert drift.dof == 3
    n, alarms = 4000, 0
    for d in rng.multivariate_normal(np.zeros(3), ca + cb, size=n):
        alarms += compare(base, _model(base.values + d, cb)).verdict == "recalibrate"
    sd = np.sqrt(n * LEVEL * (1 - LEVEL))
    assert abs(alarms - n * LEVEL) < 4 * sd


def test_no_covariance_or_another_model_is_undetermined():
    base = _model([1.0, 2.0, 3.0], np.eye(3))
    assert compare(base, _model([1.0, 2.0, 3.0], None)).verdict == "undetermined"
    other = CalibrationModel(kind="tpoint", setup=None, names=("IA",), values=[1.0],
                             covariance=[[1.0]])  # fmt: skip
    assert compare(base, other).verdict == "undetermined"


def test_the_same_gimbal_holds_and_a_moved_axis_needs_recalibrating(campaigns, capsys):
    first, again, moved = (str(campaigns / f"{n}.json") for n in ("first", "again", "moved"))
    assert main(["compare", first, again, "--out", str(campaigns / "same.json")]) == 0
    printed = capsys.readouterr().out.splitlines()  # the drift table is printed once
    assert sum(line.lstrip().startswith("platform_el_tilt_y") for line in printed) == 1
    same = json.loads((campaigns / "same.json").read_text(encoding="utf-8"))
    assert same["verdict"] == "holds" and same["p_value"] >= LEVEL
    assert main(["compare", first, moved, "--out", str(campaigns / "moved_cmp.json")]) == 3
    out = json.loads((campaigns / "moved_cmp.json").read_text(encoding="utf-8"))
    assert out["verdict"] == "recalibrate"
    assert "platform_el_tilt_y" in out["flagged"]
    tilt = out["terms"]["platform_el_tilt_y"]
    # the drift is the 20 arcsec put in, within 4 of its sigmas
    assert abs(tilt["drift_arcsec"] - 20.0) < 4 * tilt["sigma_arcsec"]
    assert abs(tilt["z"]) > 3
    capsys.readouterr()
    # --json: one JSON object on stdout, the drift of each term as in the file; --quiet: none
    assert main(["compare", first, moved, "--json"]) == 3
    summary = json.loads(capsys.readouterr().out)
    assert summary["command"] == "compare" and "recalibrate" in summary["headline"]
    row = next(s for s in summary["statistics"] if s["label"].startswith("platform_el_tilt_y"))
    assert row["value"] == pytest.approx(tilt["drift_arcsec"], rel=1e-9)
    assert main(["compare", first, again, "--quiet"]) == 0
    assert capsys.readouterr().out == ""


def test_apply_report_has_before_after_titled_maps_and_the_drift(campaigns):
    out = campaigns / "applied"
    code = main(["apply", str(campaigns / "moved.json"), str(campaigns / "moved.csv"),
                 "--baseline", str(campaigns / "first.json"), "--out", str(out)])  # fmt: skip
    assert code == 3  # written, but the calibration no longer holds
    applied = json.loads((out / "apply.json").read_text(encoding="utf-8"))
    assert applied["drift"]["verdict"] == "recalibrate"
    stats = applied["residuals"]["az"]
    assert stats["after"]["rms"] < 0.1 * stats["before"]["rms"]  # the correction works
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "## Before and after" in report and "**Verdict: recalibrate**" in report
    assert "not refitted" in report and "after the full fit" not in report
    assert (out / "report.html").is_file() and (out / "before_maps.svg").is_file()
    assert set(applied["figures"].values()) == {"before_maps.svg", "residual_maps.svg"}
    code = main(["apply", str(campaigns / "again.json"), str(campaigns / "again.csv"),
                 "--baseline", str(campaigns / "first.json"), "--out", str(out)])  # fmt: skip
    assert code == 0
    assert "**Verdict: holds**" in (out / "report.md").read_text(encoding="utf-8")


def test_apply_alone_checks_the_residuals_against_the_calibrations_own_level(campaigns):
    """The first calibration on the moved gimbal's data: residuals beyond its level."""
    out = campaigns / "applied_alone"
    code = main(["apply", str(campaigns / "first.json"), str(campaigns / "moved.csv"),
                 "--out", str(out)])  # fmt: skip
    assert code == 3
    check = json.loads((out / "apply.json").read_text(encoding="utf-8"))["check"]
    assert check["verdict"] == "recalibrate"
    assert main(["apply", str(campaigns / "first.json"), str(campaigns / "again.csv"),
                 "--out", str(out)]) == 0  # fmt: skip
    check = json.loads((out / "apply.json").read_text(encoding="utf-8"))["check"]
    assert check["verdict"] == "holds"
    assert check["test"]["p_value"] >= check["alpha"] == LEVEL
