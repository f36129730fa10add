"""The correction loop closes: correct -> predict without hand edits, every row flagged for
extrapolation and the instrument's field, corrected commands with their uncertainty."""

import numpy as np
import pytest
from helpers import csv_rows, run_cli

from isp_jax import build_problem, fit
from isp_jax.apply.extent import ENVELOPE_KEY
from isp_jax.apply.model import CalibrationModel, load_model
from isp_jax.cli import main
from isp_jax.simulate import simulate_grid
from isp_jax.units import ARCSEC

TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0,
         "platform_az_tilt_x": 90.0}  # fmt: skip


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def narrow(tmp_path_factory):
    """A kinematic model fitted over turntable azimuth and elevation +-20 deg only."""
    folder = tmp_path_factory.mktemp("narrow")
    az, el = np.meshgrid(np.arange(-20.0, 21.0, 5.0), np.arange(-20.0, 21.0, 10.0))
    poses = (np.deg2rad(az.ravel()), np.deg2rad(el.ravel()))
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=3, poses=poses)
    result = fit(build_problem(grid))
    CalibrationModel.from_fit(result).save(folder / "model.json")
    return folder, load_model(folder / "model.json")


def test_the_measured_envelope_is_saved_with_the_model(narrow):
    _, model = narrow
    envelope = model.provenance[ENVELOPE_KEY]
    np.testing.assert_allclose(envelope["turntable_az"], [-20.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(envelope["turntable_el"], [-20.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(envelope["platform_az"], [-20.0, 20.0], atol=1e-9)


def test_correct_at_170_deg_for_a_model_fitted_over_20_deg_says_extrapolated(narrow):
    _, model = narrow
    given = {"turntable_az": np.deg2rad([170.0, 10.0]), "turntable_el": np.deg2rad([0.0, 5.0])}
    corr = model.correct(np.zeros(2), np.zeros(2), given)  # 170 deg: far outside +-20.5
    assert list(corr.status) == ["extrapolated", "ok"]
    assert list(corr.extrapolated) == [True, False]
    assert list(corr.in_field) == [True, True]
    # solved all the same: the calibrated model reads the target there
    assert np.all(np.abs(corr.miss_az) < 1e-6) and np.all(np.abs(corr.miss_el) < 1e-6)


def test_a_target_outside_the_autocollimator_field_is_flagged(narrow):
    _, model = narrow
    given = {"turntable_az": np.zeros(2), "turntable_el": np.zeros(2)}
    corr = model.correct(np.deg2rad([6.0, 1.0]), np.deg2rad([0.0, 1.0]), given)
    assert list(corr.in_field) == [False, True]
    assert list(corr.status) == ["extrapolated", "ok"]


def test_corrected_commands_sd_matches_monte_carlo_over_the_covariance(narrow):
    """The implicit-function sd of the solved commands against re-solving for terms drawn
    from N(values, C): 400 draws, the sd known to about 3.5 %; bound 12 %."""
    _, model = narrow
    given = {"turntable_az": np.deg2rad([12.0, -15.0]), "turntable_el": np.deg2rad([8.0, -3.0])}
    target = np.deg2rad([0.5, -0.3]), np.deg2rad([-0.2, 0.4])
    corr = model.correct(*target, given)
    rng = np.random.default_rng(5)
    draws = rng.multivariate_normal(model.values, model.covariance, size=400)
    solved = []
    for theta in draws:
        other = CalibrationModel(kind=model.kind, setup=model.setup, names=model.names,
                                 values=theta, fixed=model.fixed)  # fmt: skip
        c = other.correct(*target, given)
        solved.append([c.commands[n] for n in corr.solved])
    mc_sd = np.std(np.asarray(solved), axis=0) / ARCSEC  # (2 commands, 2 rows)
    for k, name in enumerate(corr.solved):
        assert np.all(corr.sd[name] > 0.1)
        np.testing.assert_allclose(corr.sd[name], mc_sd[k], rtol=0.12)


def test_predict_flags_extrapolation_and_readouts_outside_the_field(narrow):
    _, model = narrow
    from isp_jax.workflows.predict import prediction_table

    commands = {
        "turntable_az": np.deg2rad([0.0, 100.0, 0.0]),
        "turntable_el": np.zeros(3),
        "platform_az": np.deg2rad([0.0, -100.0, 7.0]),
        "platform_el": np.zeros(3),
    }
    table, _ = prediction_table(model, commands)
    assert list(table["extrapolated"]) == ["false", "true", "false"]
    assert list(table["in_field"]) == ["true", "true", "false"]


def test_correct_output_is_a_valid_predict_input_and_the_loop_closes(narrow, tmp_path, capsys):
    folder, model = narrow
    targets = tmp_path / "targets.csv"
    text = "target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
    targets.write_text(text + "0,0,10,-10\n0.2,-0.1,-15,15\n0.1,0.3,170,0\n", encoding="utf-8")
    corrected = tmp_path / "corrected.csv"
    code = main(["correct", str(folder / "model.json"), "--targets", str(targets),
                 "--out", str(corrected)])  # fmt: skip
    assert code == 0  # every target reached; row 3 extrapolated: a warning, not a failure
    assert "warning: 1 solved targets outside the measured envelope" in capsys.readouterr().err
    rows = csv_rows(corrected)
    assert [r["status"] for r in rows] == ["ok", "ok", "extrapolated"]
    assert [r["extrapolated"] for r in rows] == ["false", "false", "true"]
    assert all(float(r["platform_az_sd_arcsec"]) > 0 for r in rows)
    predicted = tmp_path / "predicted.csv"
    assert main(["predict", str(folder / "model.json"), "--grid", str(corrected),
                 "--out", str(predicted)]) == 0  # fmt: skip
    back = csv_rows(predicted)
    # the CSV keeps 10 decimals of a degree (3.6e-7 arcsec)
    np.testing.assert_allclose([float(r["predicted_az_deg"]) for r in back], [0, 0.2, 0.1],
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose([float(r["predicted_el_deg"]) for r in back], [0, -0.1, 0.3],
                               atol=1e-8)  # fmt: skip
    assert [r["extrapolated"] for r in back] == ["false", "false", "true"]


@pytest.mark.slow
def test_the_readme_grids_targets_inside_the_measured_range_are_all_reached(tmp_path, capsys):
    """Issue 29: the README's example grid (its truth, 2 arcsec noise, seed 1) and 12 targets
    inside the measured turntable range: every target reached, none extrapolated although
    the solved platform commands leave the measured box by up to 1.3 deg (the correction),
    exit 0. The envelope is judged on the nominal commands, the space the grid was measured
    in; a target beyond it is still flagged."""
    truth = {"ac_zero_az": -820.0, "platform_az_zero": -180.0, "platform_el_tilt_y": 300.0}
    grid = simulate_grid(truth_arcsec=truth, noise_arcsec=2.0, seed=1)
    path = CalibrationModel.from_fit(fit(build_problem(grid))).save(tmp_path / "model.json")
    model = load_model(path)
    box = model.provenance[ENVELOPE_KEY]
    az, el = np.meshgrid(np.linspace(*box["turntable_az"], 4), np.linspace(*box["turntable_el"], 3))
    targets = tmp_path / "targets.csv"
    lines = [f"0,0,{a},{e}" for a, e in zip(az.ravel(), el.ravel(), strict=True)]
    targets.write_text("target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
                       + "\n".join([*lines, "0,0,25,0"]) + "\n", encoding="utf-8")  # fmt: skip
    out = tmp_path / "commands.csv"
    assert main(["correct", str(path), "--targets", str(targets), "--out", str(out)]) == 0
    rows = csv_rows(out)
    assert [r["status"] for r in rows] == ["ok"] * 12 + ["extrapolated"]
    assert max(abs(float(r["miss_az_arcsec"])) for r in rows) < 1e-7
    # the solved commands of the corners leave the measured platform box by the correction
    platform_az = [float(r["platform_az_deg"]) for r in rows[:12]]
    lo, hi = box["platform_az"]
    assert min(platform_az) < lo - 0.5 and max(platform_az) > hi + 0.5
    assert "rows 13" in capsys.readouterr().err


def test_predict_passes_corrects_unsolved_rows_through_with_their_status(narrow, tmp_path, capsys):
    """correct's whole output to predict: every row back, the unsolved ones (no_solution,
    invalid_target: empty commands) with their status, empty predictions and a count."""
    folder, _ = narrow
    targets = tmp_path / "targets.csv"
    text = "target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
    targets.write_text(text + "0,0,10,-10\n100,89.9,0.1,0.1\n0.1,0.3,5,0\n,0.3,5,0\n",
                       encoding="utf-8")  # fmt: skip
    corrected = tmp_path / "corrected.csv"
    assert main(["correct", str(folder / "model.json"), "--targets", str(targets),
                 "--out", str(corrected)]) == 3  # fmt: skip
    status = [r["status"] for r in csv_rows(corrected)]
    assert status == ["ok", "no_solution", "ok", "invalid_target"]
    predicted = tmp_path / "predicted.csv"
    capsys.readouterr()
    code, err, out = run_cli(["predict", str(folder / "model.json"), "--grid", str(corrected),
                              "--out", str(predicted)], capsys)  # fmt: skip
    assert code == 0
    assert "2 of 4 rows passed through without a prediction" in out + err
    back = csv_rows(predicted)
    assert [r["status"] for r in back] == status
    assert [r["turntable_az_deg"] != "" for r in back] == [True, True, True, True]
    for r, solved in zip(back, (True, False, True, False), strict=True):
        cells = [r[k] for k in ("platform_az_deg", "predicted_az_deg", "error_el_arcsec",
                                "error_az_hi95", "extrapolated", "in_field")]  # fmt: skip
        assert all(c != "" for c in cells) if solved else all(c == "" for c in cells)
    np.testing.assert_allclose([float(back[i]["predicted_az_deg"]) for i in (0, 2)], [0, 0.1],
                               atol=1e-8)  # fmt: skip


@pytest.mark.parametrize("status", [None, "ok"])
def test_predict_refuses_an_empty_command_cell_elsewhere(narrow, tmp_path, capsys, status):
    """An empty cell in a table that is not correct's output, or in a row correct solved,
    is an error: exit 2, one line naming the line and column, nothing written."""
    folder, _ = narrow
    head = "turntable_az_deg,turntable_el_deg" + (",status" if status else "")
    tail = f",{status}" if status else ""
    poses = tmp_path / "poses.csv"
    poses.write_text(f"{head}\n10,-10{tail}\n,5{tail}\n", encoding="utf-8")
    out = tmp_path / "predicted.csv"
    code, err, _ = run_cli(["predict", str(folder / "model.json"), "--grid", str(poses),
                            "--out", str(out)], capsys)  # fmt: skip
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "line 3" in err and "turntable_az_deg" in err and "empty" in err
    assert not out.exists()
