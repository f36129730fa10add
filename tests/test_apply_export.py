"""``isp-jax export``: a correction table and coefficients a controller loads, evaluated
without JAX by the exported ``evaluate_correction.py``, against the full model."""

import json
import subprocess
import sys

import numpy as np
import pytest

from isp_jax import build_problem, fit
from isp_jax.apply.model import CalibrationModel, load_model
from isp_jax.cli import main
from isp_jax.simulate import simulate_grid
from isp_jax.units import ARCSEC

TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0,
         "platform_az_tilt_x": 90.0}  # fmt: skip
#: bilinear interpolation on a 2 deg grid of corrections of ~300": measured 0.076"
BOUND_2DEG_ARCSEC = 0.1

NO_JAX = """
import json, sys
sys.modules["jax"] = None  # any import of jax (or of isp_jax) now fails
sys.path.insert(0, sys.argv[1])
import evaluate_correction
points = json.loads(sys.argv[2])
table = evaluate_correction.load(sys.argv[1])
corr = table.correction(points["az"], points["el"])
sent = table.corrected({"turntable_az": points["az"], "turntable_el": points["el"]})
print(json.dumps({"corr": {k: v.tolist() for k, v in corr.items()},
                  "sent": {k: v.tolist() for k, v in sent.items()},
                  "jax": "jax" in sys.modules and sys.modules["jax"] is not None}))
"""


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    az, el = np.meshgrid(np.arange(-20.0, 21.0, 5.0), np.arange(-20.0, 21.0, 10.0))
    poses = (np.deg2rad(az.ravel()), np.deg2rad(el.ravel()))
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=3, poses=poses)
    CalibrationModel.from_fit(fit(build_problem(grid))).save(folder / "model.json")
    code = main(["export", str(folder / "model.json"), "--step-deg", "2",
                 "--out", str(folder / "export")])  # fmt: skip
    return folder, code


def test_export_writes_the_table_the_coefficients_and_the_convention(exported):
    folder, code = exported
    assert code == 0  # every node of the measured envelope solved, none extrapolated
    out = folder / "export"
    meta = json.loads((out / "coefficients.json").read_text(encoding="utf-8"))
    assert meta["format"] == "isp_jax.export"
    assert meta["convention"].startswith("sent = nominal + correction")
    assert meta["solved"] == ["platform_az", "platform_el"]
    assert meta["nominal"]["platform_az"] == "-turntable_az"
    assert meta["grid"]["first"]["command"] == "turntable_az"
    assert meta["grid"]["first"]["values_deg"] == [float(x) for x in range(-20, 21, 2)]
    assert meta["nodes"] == {"n": 441, "ok": 441, "extrapolated": 0, "not_solved": 0}
    assert set(meta["model"]["terms"]) >= set(TRUTH)
    assert 0 < max(meta["interpolation_error_arcsec"].values()) < BOUND_2DEG_ARCSEC
    header = [line for line in (out / "correction_table.csv").read_text().splitlines()
              if not line.startswith("#")][0]  # fmt: skip
    assert header.split(",")[:4] == ["turntable_az_deg", "turntable_el_deg",
                                     "correction_platform_az_arcsec",
                                     "correction_platform_el_arcsec"]  # fmt: skip


def test_the_exported_evaluator_runs_without_jax_and_matches_the_full_model(exported):
    """At random poses inside the grid the numpy-only bilinear table and the full model's
    inverse differ by less than the bound the export states (its cell-centre maximum),
    and the commands it sends make the calibrated model read the ideal readout."""
    folder, _ = exported
    out = folder / "export"
    meta = json.loads((out / "coefficients.json").read_text(encoding="utf-8"))
    rng = np.random.default_rng(2)
    az, el = rng.uniform(-20, 20, 60), rng.uniform(-20, 20, 60)
    az[0], el[0], az[1], el[1] = 25.0, 0.0, 0.0, 0.0  # outside the grid; on a node
    points = json.dumps({"az": az.tolist(), "el": el.tolist()})
    run = subprocess.run([sys.executable, "-c", NO_JAX, str(out), points], capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    got = json.loads(run.stdout)
    assert got["jax"] is False
    model = load_model(folder / "model.json")
    given = {"turntable_az": np.deg2rad(az[1:]), "turntable_el": np.deg2rad(el[1:])}
    nominal = model.setup.pose_commands(given["turntable_az"], given["turntable_el"])
    at = model.predict(nominal)  # the ideal readout: the readout less the predicted error
    ideal_az, ideal_el = at.readout_az - at.error_az * ARCSEC, at.readout_el - at.error_el * ARCSEC
    corr = model.correct(ideal_az, ideal_el, given)
    for name in ("platform_az", "platform_el"):
        table = np.asarray(got["corr"][name], dtype=float)
        assert np.isnan(table[0])  # no extrapolation
        full = (corr.commands[name] - nominal[name]) / ARCSEC
        bound = meta["interpolation_error_arcsec"][name]
        assert abs(table[1] - full[0]) < 1e-5  # a node: the table's own value
        assert np.max(np.abs(table[1:] - full)) <= 1.25 * bound
        assert np.max(np.abs(table[1:] - full)) > 1e-4  # interpolation, not a lookup
    sent = {k: np.deg2rad(np.asarray(v, dtype=float)[1:]) for k, v in got["sent"].items()}
    pred = model.predict(sent)
    assert np.max(np.abs(pred.readout_az - ideal_az) / ARCSEC) < BOUND_2DEG_ARCSEC
    assert np.max(np.abs(pred.readout_el - ideal_el) / ARCSEC) < BOUND_2DEG_ARCSEC


def test_the_exported_evaluator_without_numpy_says_it_needs_numpy(exported):
    folder, _ = exported
    script = ("import sys; sys.modules['numpy'] = None; sys.path.insert(0, sys.argv[1]); "
              "import evaluate_correction")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", script, str(folder / "export")],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode != 0
    assert "evaluate_correction.py needs numpy (and nothing else): pip install numpy" in proc.stderr


def test_export_refuses_a_bad_grid_and_keeps_the_previous_folder(exported, tmp_path):
    folder, _ = exported
    before = (folder / "export" / "coefficients.json").read_text(encoding="utf-8")
    code = main(["export", str(folder / "model.json"), "--grid", "0:10,0:10:1",
                 "--out", str(folder / "export")])  # fmt: skip
    assert code == 2
    assert (folder / "export" / "coefficients.json").read_text(encoding="utf-8") == before
