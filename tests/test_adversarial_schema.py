"""Adversarial: the model.json schema (issue 32), every field checked at the edge.

Families: a tampered envelope (``provenance.measured_envelope_deg``: a string, a list, an
entry null, a string or of the wrong length, reversed, a command missing), numbers too
large for a float (an integer term, a standard error, a covariance entry), the
statistics that readers use, the noise contract's object (``sigma_arcsec``, ``noise``),
posterior draws that are not the model's. From Python each is an
:class:`~isp_jax.errors.InputError` naming the field; from every command that reads a
model (predict, correct, apply, export, compare) exit 2 with one line and nothing written.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from helpers import run_cli as _run

from isp_jax import build_problem, simulate_grid
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.model import load_model
from isp_jax.apply.model_schema import check_model_json
from isp_jax.apply.modelfile import model_to_json
from isp_jax.data import parse_grid_spec
from isp_jax.errors import InputError

FREE = ("ac_zero_az", "ac_zero_el", "platform_el_tilt_y")
ENVELOPE = ("provenance", "measured_envelope_deg")


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def model_json() -> dict:
    """A valid model.json dict with a measured envelope, the noise object and draws."""
    grid = simulate_grid(poses=parse_grid_spec("-10:10:10,-10:0:10"))
    problem = build_problem(grid, free=FREE)
    cov = np.diag([4.0, 9.0, 1.0])
    draws = np.random.default_rng(0).multivariate_normal([-30.0, 12.0, 90.0], cov, 200)
    model = Calibration.from_problem(problem, np.median(draws, axis=0), covariance=cov,
                                     draws=draws)  # fmt: skip
    obj = model_to_json(model)
    obj["sigma_arcsec"] = 1.5
    obj["noise"] = {"sigma_arcsec": 1.5, "dof": 3, "statistic": "residual_rms",
                    "n_residuals": 12, "population": None}  # fmt: skip
    assert set(obj["provenance"]["measured_envelope_deg"]) >= {"turntable_az", "turntable_el"}
    return obj


def _set(path, value):
    def edit(m):
        target = m
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


def _envelope(name, value):
    return lambda m: m["provenance"]["measured_envelope_deg"].__setitem__(name, value)


def _population(**fields):
    population = {"log_sigma_mean": 0.3, "log_sigma_sd": 0.2, "n_nights": 4} | fields
    return lambda m: m["noise"].__setitem__("population", population)


# name -> (edit, the field the message names)
CASES = {
    "envelope a string": (_set(ENVELOPE, "everywhere"), "measured_envelope_deg"),
    "envelope a list": (_set(ENVELOPE, [[0, 1], [2, 3]]), "measured_envelope_deg"),
    "envelope entry null": (_envelope("turntable_az", None), "turntable_az"),
    "envelope entry a string": (_envelope("turntable_az", "-10:10"), "turntable_az"),
    "envelope entry of 3": (_envelope("turntable_az", [-10, 0, 10]), "turntable_az"),
    "envelope entry of 1": (_envelope("turntable_az", [-10]), "turntable_az"),
    "envelope entry of strings": (_envelope("turntable_az", ["-10", "10"]), "turntable_az"),
    "envelope entry reversed": (_envelope("turntable_az", [10.0, -10.0]), "lo <= hi"),
    "envelope entry NaN": (_envelope("turntable_az", [float("nan"), 1.0]), "finite"),
    "envelope entry huge integer": (_envelope("turntable_el", [0, 10**400]), "digits"),
    "envelope command missing": (lambda m: m["provenance"]["measured_envelope_deg"].pop(
        "turntable_az"), "turntable_az"),
    "provenance a list": (_set(["provenance"], [1]), "provenance"),
    "term an integer too large": (lambda m: m["terms"]["ac_zero_az"].__setitem__(
        "value", 10**400), "terms.ac_zero_az.value"),
    "held term an integer too large": (lambda m: m["terms"]["platform_az_zero"].__setitem__(
        "value", -(10**309)), "terms.platform_az_zero.value"),
    "stderr an integer too large": (lambda m: m["terms"]["ac_zero_az"].__setitem__(
        "stderr", 10**400), "terms.ac_zero_az.stderr"),
    "stderr 1e300": (lambda m: m["terms"]["ac_zero_az"].__setitem__("stderr", 1e300),
                     "terms.ac_zero_az.stderr"),
    "stderr negative": (lambda m: m["terms"]["ac_zero_az"].__setitem__("stderr", -1.0),
                        "terms.ac_zero_az.stderr"),
    "stderr a string": (lambda m: m["terms"]["ac_zero_az"].__setitem__("stderr", "1"),
                        "terms.ac_zero_az.stderr"),
    "free flag a string": (lambda m: m["terms"]["ac_zero_az"].__setitem__("free", "yes"),
                           "terms.ac_zero_az.free"),
    "unit a number": (lambda m: m["terms"]["ac_zero_az"].__setitem__("unit", 1), "unit"),
    "covariance entry 1e300": (lambda m: m["covariance"]["matrix"][0].__setitem__(0, 1e300),
                               "covariance.matrix[0][0]"),
    "commands a string": (_set(["commands"], "turntable_az"), "commands"),
    "kind a number": (_set(["kind"], 3), "kind"),
    "statistics channels a number": (lambda m: m["statistics"].__setitem__("channels", 5),
                                     "statistics.channels"),
    "statistics sigma a string": (lambda m: m["statistics"].__setitem__("sigma_arcsec", "2"),
                                  "statistics.sigma_arcsec"),
    "statistics sigma per channel 0": (lambda m: m["statistics"].__setitem__(
        "sigma_arcsec", {"az": 0.0}), "statistics.sigma_arcsec.az"),
    "statistics dof negative": (lambda m: m["statistics"].__setitem__("dof", -3),
                                "statistics.dof"),
    "statistics converged a string": (lambda m: m["statistics"].__setitem__("converged", "no"),
                                      "statistics.converged"),
    "sigma_arcsec a string": (_set(["sigma_arcsec"], "1.5"), "sigma_arcsec"),
    "sigma_arcsec 0": (_set(["sigma_arcsec"], 0), "sigma_arcsec"),
    "noise a list": (_set(["noise"], [1.5]), "noise"),
    "noise sigma another number": (lambda m: m["noise"].__setitem__("sigma_arcsec", 2.5),
                                   "noise.sigma_arcsec"),
    "noise sigma negative": (lambda m: m["noise"].__setitem__("sigma_arcsec", -1.0),
                             "noise.sigma_arcsec"),
    "noise dof fractional": (lambda m: m["noise"].__setitem__("dof", 2.5), "noise.dof"),
    "noise statistic unknown": (lambda m: m["noise"].__setitem__("statistic", "guess"),
                                "noise.statistic"),
    "noise residuals a string": (lambda m: m["noise"].__setitem__("n_residuals", "12"),
                                 "noise.n_residuals"),
    "population a number": (lambda m: m["noise"].__setitem__("population", 3.0),
                            "noise.population"),
    "population sd negative": (_population(log_sigma_sd=-0.1), "log_sigma_sd"),
    "population mean NaN": (_population(log_sigma_mean=float("nan")), "log_sigma_mean"),
    "population of no nights": (_population(n_nights=0), "n_nights"),
    "draws 5000 arcsec off": (lambda m: m["posterior"].__setitem__("draws", [
        [v + 5000.0 for v in row] for row in m["posterior"]["draws"]]), "posterior.draws"),
}  # fmt: skip


def _write(tmp_path, model_json, edit) -> str:
    m = copy.deepcopy(model_json)
    edit(m)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(m))  # NaN written as NaN: what a hand edit may leave
    return path


def test_the_untampered_model_and_its_noise_load(model_json, tmp_path):
    model = load_model(_write(tmp_path, model_json, lambda m: None))
    assert model.names == FREE and model.draws.shape == (200, 3)
    check_model_json(model_json)


@pytest.mark.parametrize("drop", [("noise",), ("noise", "sigma_arcsec"), ("sigma_arcsec",)])
def test_a_model_without_the_noise_object_is_noise_unknown_not_an_error(model_json, tmp_path,
                                                                          drop):  # fmt: skip
    def edit(m):
        for key in drop:
            m.pop(key)

    assert load_model(_write(tmp_path, model_json, edit)).names == FREE


def test_a_population_noise_object_loads(model_json, tmp_path):
    assert load_model(_write(tmp_path, model_json, _population())).names == FREE


@pytest.mark.parametrize("edit, field", CASES.values(), ids=CASES.keys())
def test_a_field_breaking_the_schema_is_one_input_error_naming_it(model_json, tmp_path, edit,
                                                                  field):  # fmt: skip
    path = _write(tmp_path, model_json, edit)
    with pytest.raises(InputError) as info:
        load_model(path)
    message = str(info.value)
    assert field in message and str(path) in message and "\n" not in message, message


COMMANDS = {
    "predict": lambda t: ["predict", t / "model.json", "--grid=-10:10:10,-10:0:10",
                          "--out", t / "o.csv"],
    "correct": lambda t: ["correct", t / "model.json", "--targets", t / "t.csv",
                          "--out", t / "o.csv"],
    "apply": lambda t: ["apply", t / "model.json", t / "g.csv", "--out", t / "o"],
    "export": lambda t: ["export", t / "model.json", "--out", t / "o"],
    "compare": lambda t: ["compare", t / "model.json", t / "model.json", "--out",
                          t / "o.json"],
}  # fmt: skip


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("case", ["envelope a string", "envelope entry null",
                                  "envelope entry of 3", "term an integer too large",
                                  "statistics channels a number"])  # fmt: skip
def test_every_command_that_reads_a_model_refuses_it_in_one_line(model_json, tmp_path, capsys,
                                                                command, case):  # fmt: skip
    _write(tmp_path, model_json, CASES[case][0])
    (tmp_path / "t.csv").write_text("target_az_deg,target_el_deg\n0.001,0.001\n")
    (tmp_path / "g.csv").write_text("turntable_az_deg,turntable_el_deg,readout_az_arcsec,"
                                    "readout_el_arcsec\n0,0,1,1\n10,0,1,1\n")  # fmt: skip
    code, err, _ = _run(COMMANDS[command](tmp_path), capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert CASES[case][1] in err, err
    assert not any((tmp_path / n).exists() for n in ("o.csv", "o", "o.json"))
