"""``isp-jax predict``, ``correct`` and ``apply`` end to end, in process, on saved models."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import csv_rows

from isp_jax import build_problem, fit
from isp_jax.apply.model import CalibrationModel, load_model
from isp_jax.cli import main
from isp_jax.data import write_grid
from isp_jax.io import read_tpoint
from isp_jax.simulate import simulate_grid

MMT_RUN = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"
TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0, "platform_el_tilt_z": 45.0,
         "platform_az_tilt_x": 90.0, "platform_az_tilt_y": -90.0}  # fmt: skip
BAND_COLUMNS = [
    f"error_{c}_{s}{p}" for p in ("95", "68") for c in ("az", "el") for s in ("lo", "hi")
]


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def grid_fit(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grid")
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=4)
    write_grid(folder / "grid.csv", grid)
    result = fit(build_problem(grid))
    CalibrationModel.from_fit(result).save(folder / "model.json")
    return folder, grid, result


def test_predict_csv_has_the_contract_columns_and_bands(grid_fit):
    folder, _, result = grid_fit
    out = folder / "pred.csv"
    assert main(["predict", str(folder / "model.json"), "--grid=-20:20:20,-10:10:10",
                 "--out", str(out)]) == 0  # fmt: skip
    rows = csv_rows(out)
    assert len(rows) == 9
    columns = ["turntable_az_deg", "turntable_el_deg", "platform_az_deg", "platform_el_deg",
               "predicted_az_deg", "predicted_el_deg", "error_az_arcsec",
               "error_el_arcsec"]  # fmt: skip
    assert list(rows[0]) == columns + BAND_COLUMNS + ["extrapolated", "in_field"]
    for row in rows:
        e, lo, hi = (float(row[k]) for k in ("error_az_arcsec", "error_az_lo95", "error_az_hi95"))
        lo68, hi68 = float(row["error_az_lo68"]), float(row["error_az_hi68"])
        assert lo < lo68 < e < hi68 < hi
        np.testing.assert_allclose((hi - lo) / (hi68 - lo68), 1.959964, rtol=1e-5)
    # the prediction at a pose equals the fitted model's readout there (same model)
    model = load_model(folder / "model.json")
    pose = model.setup.pose_commands(np.deg2rad(-20.0), np.deg2rad(-10.0))
    np.testing.assert_allclose(float(rows[0]["error_az_arcsec"]),
                               model.predict(pose).error_az, atol=1e-6)  # fmt: skip


def test_correct_round_trip_through_the_cli(grid_fit, tmp_path):
    folder, _, _ = grid_fit
    targets = tmp_path / "targets.csv"
    targets.write_text("target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
                       "0,0,10,-10\n0.2,-0.1,-25,15\n0,95,0,0\n", encoding="utf-8")  # fmt: skip
    out = tmp_path / "corr.csv"
    assert (
        main(["correct", str(folder / "model.json"), "--targets", str(targets), "--out", str(out)])
        == 3
    )  # fmt: skip  (row 3 is unreachable; row 2 outside the measured turntable azimuths: a warning)
    rows = csv_rows(out)
    assert [r["status"] for r in rows] == ["ok", "extrapolated", "invalid_target"]
    assert [r["extrapolated"] for r in rows[:2]] == ["false", "true"]
    assert rows[2]["platform_az_deg"] == ""
    model = load_model(folder / "model.json")
    cmd = {k: np.deg2rad([float(r[f"{k}_deg"]) for r in rows[:2]]) for k in model.commands}
    pred = model.predict(cmd)
    # the CSV keeps 10 decimals of a degree: 3.6e-7 arcsec
    np.testing.assert_allclose(np.degrees(pred.readout_az), [0.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(np.degrees(pred.readout_el), [0.0, -0.1], atol=1e-9)


def test_apply_on_its_own_data_reproduces_the_fit_statistics(grid_fit, tmp_path):
    folder, _, result = grid_fit
    out = tmp_path / "applied"
    assert main(["apply", str(folder / "model.json"), str(folder / "grid.csv"),
                 "--out", str(out)]) == 0  # fmt: skip
    applied = json.loads((out / "apply.json").read_text(encoding="utf-8"))
    fitted = result.to_json()["residuals"]
    for ch in ("az", "el"):
        for stage in fitted[ch]:
            for stat in ("mean", "rms", "max", "min"):
                got, want = applied["residuals"][ch][stage][stat], fitted[ch][stage][stat]
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    rows = csv_rows(out / "residuals.csv")
    r = np.array([float(row["residual_az_arcsec"]) for row in rows])
    np.testing.assert_allclose(r, np.asarray(result.residuals)[:63], atol=1e-6)
    assert {row["flagged"] for row in rows} == {"false"}


def test_mod_file_round_trip_through_load_model_and_apply(tmp_path):
    run = read_tpoint(MMT_RUN)
    result = fit(build_problem(run, model="tpoint"))
    folder = tmp_path / "fit"
    assert main(["fit", str(MMT_RUN), "--out", str(folder)]) == 0
    model = load_model(folder / "model.mod")
    assert model.kind == "tpoint" and model.names == result.names
    np.testing.assert_allclose(model.values, result.value, atol=5e-5)  # 4 decimals written
    # the file's sigmas are TPOINT's, ours * sqrt((2n - m) / n) (docs/formats/mod.md);
    # the model read from it converts them back to our standard errors
    scale = np.sqrt((2 * run.n_used - len(result.names)) / run.n_used)
    np.testing.assert_allclose(model.stderr * scale, np.asarray(result.stderr) * scale,
                               atol=5e-5)  # fmt: skip
    out = tmp_path / "applied"
    assert main(["apply", str(folder / "model.mod"), str(MMT_RUN), "--out", str(out)]) == 0
    applied = json.loads((out / "apply.json").read_text(encoding="utf-8"))
    fitted = json.loads((folder / "fit.json").read_text(encoding="utf-8"))
    np.testing.assert_allclose(applied["sky_rms_arcsec"], fitted["sky_rms_arcsec"], rtol=1e-4)
    rows = csv_rows(out / "residuals.csv")
    assert "residual_az_sky_arcsec" in rows[0] and len(rows) == run.n_obs
    # the telescope's inverse: both axes, from the .mod file
    pred = model.predict({"az": np.deg2rad([30.0]), "el": np.deg2rad([45.0])})
    corr = model.correct(pred.readout_az, pred.readout_el)
    np.testing.assert_allclose(np.degrees(corr.commands["az"]), 30.0, atol=1e-12)


def test_model_json_round_trip_keeps_every_term(grid_fit):
    folder, _, result = grid_fit
    obj = json.loads((folder / "model.json").read_text(encoding="utf-8"))
    assert obj["kind"] == "kinematic" and obj["setup"]["name"] == "paper"
    assert set(obj["terms"]) == set(result.names) | set(result.problem.fixed)
    assert all(t["unit"] == "arcsec" for t in obj["terms"].values())
    model = load_model(folder / "model.json")
    np.testing.assert_array_equal(model.values, result.value)
    np.testing.assert_array_equal(model.covariance, result.covariance)
    assert "free terms" in repr(model) and len(repr(model)) < 120
    assert "platform_el_tilt_y" in model.summary() and "<table>" in model._repr_html_()


@pytest.mark.parametrize("text, match", [("{", "not valid JSON"), ('{"format": "x"}', "not an"),
                                         ("caption\nT 1 1 1\nEND\n", "no terms")])  # fmt: skip
def test_bad_model_files_are_input_errors(tmp_path, capsys, text, match):
    bad = tmp_path / "m.json"
    bad.write_text(text, encoding="utf-8")
    assert main(["predict", str(bad), "--grid", "paper", "--out", str(tmp_path / "p.csv")]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()


def test_predict_grid_from_a_csv_of_commands(grid_fit, tmp_path):
    folder, _, _ = grid_fit
    poses = tmp_path / "poses.csv"
    poses.write_text("turntable_az_deg,turntable_el_deg\n5,5\n-5,10\n", encoding="utf-8")
    out = tmp_path / "pred.csv"
    assert main(["predict", str(folder / "model.json"), "--grid", str(poses),
                 "--out", str(out)]) == 0  # fmt: skip
    rows = csv_rows(out)
    assert [float(r["platform_az_deg"]) for r in rows] == [-5.0, 5.0]
