"""Mixed conventions found (the 5.9" trap): a model of the MMT's TPOINT file of 2021-08-21
applied to the mount's raw log of the same night, whose elevations lack the file's -5.9"."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isp_jax.cli import main

DATA = Path(__file__).parent / "data"
TPOINT_FILE = DATA / "mmt_k_and_e_20210821.dat"
RAW_LOG = DATA / "mmt_raw_20210821.dat"


def _apply(tmp_path, model, run, name, code=0):
    out = tmp_path / name
    assert main(["apply", str(model), str(run), "--out", str(out)]) == code
    return json.loads((out / "apply.json").read_text())["constant_offset"]


def test_the_raw_logs_missing_offset_is_found_and_measured(tmp_path):
    fitted = tmp_path / "fit"
    assert main(["fit", str(TPOINT_FILE), "--out", str(fitted)]) == 0
    own = _apply(tmp_path, fitted / "model.json", TPOINT_FILE, "own")
    assert own["significant"] == []  # IA, IE fitted: the means vanish on the model's own run
    assert abs(own["el_mean_arcsec"]) < 1e-9 and own["el_se_arcsec"] > 0
    # the 5.9" the file and the log disagree by: the model's forecast fails (exit 3)
    raw = _apply(tmp_path, fitted / "model.json", RAW_LOG, "raw", code=3)
    assert raw["significant"] == ["el"]
    # the file's comments state -5.9": measured +5.900 +- 0.084, azimuth 0.001 +- 0.063
    assert abs(raw["el_mean_arcsec"] - 5.9) < 3 * raw["el_se_arcsec"]
    assert abs(raw["az_sky_mean_arcsec"]) < 3 * raw["az_sky_se_arcsec"]


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_the_terminal_warns_in_one_line(tmp_path):
    fitted = tmp_path / "fit"
    assert main(["fit", str(TPOINT_FILE), "--out", str(fitted)]) == 0
    done = subprocess.run([sys.executable, "-m", "isp_jax", "apply", str(fitted / "model.mod"),
                           str(RAW_LOG), "--out", str(tmp_path / "raw")],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 3  # the offset: the night is beyond the model's forecast
    warning = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and "elevation +5.90" in warning[0] and "--refit IA,IE" in warning[0]


def test_constant_offset_counts_standard_errors():
    from types import SimpleNamespace

    from isp_jax.pointing.offsets import constant_offset

    rng = np.random.default_rng(3)
    r = np.concatenate([rng.normal(0.0, 1.0, 100), rng.normal(0.6, 1.0, 100)])
    problem = SimpleNamespace(residuals=lambda theta: r, mask=np.ones(200),
                              channels=np.array(["az"] * 100 + ["el"] * 100))  # fmt: skip
    found = constant_offset(problem, np.zeros(1))
    se = np.std(r[100:], ddof=1) / 10
    np.testing.assert_allclose(found["el_se_arcsec"], se)
    assert found["significant"] == (["el"] if abs(np.mean(r[100:])) > 4 * se else [])
    assert "az" not in constant_offset(problem, np.zeros(1), threshold_se=100.0)["significant"]
