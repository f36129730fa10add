"""``isp-jax fit`` end to end, in process: the example, a simulated grid, a TPOINT run, errors."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.cli import main
from isp_jax.data import parse_grid_spec, write_grid
from isp_jax.report.fit_report import stat_in_deg
from isp_jax.simulate import simulate_grid

MMT_RUN = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"
STAT_KEYS = {"mean", "variance", "max", "min", "rms", "unit"}
# A small grid for the cheap (paper-model) fits; its compiles are shared with test_report.
SMALL_GRID = "-20:20:10,-20:10:10"
# Round trip on the paper grid with the default free set: the same compiled fit as the example.
TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0, "platform_el_tilt_z": 45.0,
         "platform_az_tilt_x": 90.0, "platform_az_tilt_y": -90.0}  # fmt: skip


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    # The CLI turns on JAX's persistent compilation cache; keep the test process clean.
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    """``isp-jax fit --out DIR`` on the embedded example, run once for several tests."""
    out = tmp_path_factory.mktemp("demo")
    with pytest.MonkeyPatch.context() as mp, _Capture() as cap:
        mp.setenv("ISP_JAX_CACHE_DIR", "off")
        code = main(["fit", "--out", str(out)])
    return code, cap.out, out


class _Capture:
    """Capture stdout in a module-scoped fixture (capsys is function-scoped)."""

    def __enter__(self):
        import contextlib
        import io

        self._buffer = io.StringIO()
        self._redirect = contextlib.redirect_stdout(self._buffer)
        self._redirect.__enter__()
        return self

    def __exit__(self, *exc):
        self._redirect.__exit__(*exc)
        self.out = self._buffer.getvalue()


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()} if folder.exists() else set()


def test_example_fit_says_so_and_ends_with_the_report_path(example_run):
    code, out, folder = example_run
    lines = out.strip().splitlines()
    assert code == 0
    assert "embedded SIMULATED example" in lines[0]
    assert lines[-1].endswith(str(folder / "report.md"))
    assert {"fit.json", "report.md", "report.html", "azimuth_compensation.svg",
            "residual_maps.svg", "correlation.svg"} <= _files(folder)  # fmt: skip


def test_example_fit_json_has_the_issue_schema(example_run):
    fit_json = json.loads((example_run[2] / "fit.json").read_text())
    assert fit_json["model"] == "kinematic" and fit_json["converged"] is True
    assert isinstance(fit_json["iterations"], int)
    for p in fit_json["parameters"].values():
        assert set(p) == {"value", "stderr", "unit", "free"} and p["unit"] == "arcsec"
    free = [n for n, p in fit_json["parameters"].items() if p["free"]]
    assert fit_json["correlation"]["names"] == free
    assert np.shape(fit_json["correlation"]["matrix"]) == (len(free), len(free))
    for channel in ("az", "el"):
        for stage in ("before", "eta_only", "after"):
            assert STAT_KEYS <= set(fit_json["residuals"][channel][stage])
    assert fit_json["input"]["embedded_example"] is True


def test_example_report_carries_the_table2_numbers(example_run):
    folder = example_run[2]
    fit_json = json.loads((folder / "fit.json").read_text())
    text = (folder / "report.md").read_text()
    az = fit_json["residuals"]["az"]
    for stage in ("before", "eta_only", "after"):
        assert f"{stat_in_deg('variance', az[stage]['variance']):.4f}" in text
        assert f"{stat_in_deg('mean', az[stage]['mean']):.4f}" in text
    assert "-0.1703" in text and "0.0492" in text  # the paper's own numbers beside them
    assert "SIMULATED" in text and "identifiable" in text
    html = (folder / "report.html").read_text()
    assert "<table>" in html and 'src="data:image/svg+xml;base64,' in html  # figures embedded


def test_example_fit_is_consistent_with_its_truth(example_run):
    """The example's free terms are its truth terms: each within 3.5 standard errors."""
    fit_json = json.loads((example_run[2] / "fit.json").read_text())
    truth = fit_json["input"]["truth_arcsec"]
    for name, p in fit_json["parameters"].items():
        if p["free"]:
            assert abs(p["value"] - truth.get(name, 0.0)) < 3.5 * p["stderr"], name


def _small_grid(tmp_path) -> Path:
    grid = simulate_grid(
        truth_arcsec={"ac_zero_az": -30.0}, noise_arcsec=2.0, seed=5,
        poses=parse_grid_spec(SMALL_GRID),
    )  # fmt: skip
    return write_grid(tmp_path / "grid.csv", grid)


def test_simulate_then_fit_recovers_the_truth_within_stderr(tmp_path, capsys):
    grid = write_grid(tmp_path / "grid.csv", simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0))
    out = tmp_path / "fit"
    assert main(["fit", str(grid), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].endswith("report.md")
    params = json.loads((out / "fit.json").read_text())["parameters"]
    assert {n for n, p in params.items() if p["free"]} == set(TRUTH)  # the default free set
    for name, true in TRUTH.items():
        assert params[name]["stderr"] < 20.0
        assert abs(params[name]["value"] - true) < 4.0 * params[name]["stderr"], name


def test_paper_model_fit(tmp_path):
    out = tmp_path / "paper"
    argv = ["fit", str(_small_grid(tmp_path)), "--model", "paper", "--sigma-arcsec", "2",
            "--out", str(out)]  # fmt: skip
    # The paper model's three terms cannot absorb the kinematic chain's tilts on 20 poses:
    # the fit converges, the scatter is far above the stated 2 arcsec, and it says so (exit 3).
    assert main(argv) == 3
    fit_json = json.loads((out / "fit.json").read_text())
    assert fit_json["model"] == "paper" and fit_json["converged"] is True
    assert fit_json["verdict"]["trusted"] is False
    assert any("stated --sigma-arcsec" in r for r in fit_json["verdict"]["reasons"])
    assert fit_json["parameters"]["az_zero"]["value"] == pytest.approx(
        -30.0, abs=4 * fit_json["parameters"]["az_zero"]["stderr"]
    )


def test_tpoint_run_fit_and_report(tmp_path):
    """The MMT run (TPOINT format detected): reference IA, sky statistics, TPOINT table, plots."""
    out = tmp_path / "mmt"
    assert (
        main(["fit", str(MMT_RUN), "--terms", "IA,IE,NPAE,CA,AN,AW,TF,TX", "--out", str(out)]) == 0
    )
    fit_json = json.loads((out / "fit.json").read_text())
    assert fit_json["model"] == "tpoint"
    assert fit_json["parameters"]["IA"]["value"] == pytest.approx(1209.2612, abs=fit_json[
        "parameters"]["IA"]["stderr"])  # fmt: skip
    assert 0 < fit_json["sky_rms_arcsec"] < fit_json["popn_sd_arcsec"]
    assert {"sky_residuals.svg", "correlation.svg"} <= _files(out)
    text = (out / "report.md").read_text()
    assert "TPOINT-style coefficients" in text and "Popn SD" in text and "Sky RMS" in text
    assert "azimuth_compensation.svg" not in text and "Table 2" not in text


def test_forced_non_convergence_exits_3_with_results(tmp_path, capsys):
    out = tmp_path / "stuck"
    argv = ["fit", str(_small_grid(tmp_path)), "--model", "paper", "--free", "az_zero,az_nonorth",
            "--fix", "az_collim=20", "--max-steps", "1", "--out", str(out)]  # fmt: skip
    assert main(argv) == 3
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines()[-1].endswith("report.md")
    assert len(captured.err.strip().splitlines()) == 1 and "not converged" in captured.err
    fit_json = json.loads((out / "fit.json").read_text())
    assert fit_json["converged"] is False and fit_json["message"]
    assert fit_json["parameters"]["az_collim"] == {
        "value": 20.0, "stderr": None, "unit": "arcsec", "free": False
    }  # fmt: skip
    assert "did NOT converge" in (out / "report.md").read_text()


def _bad_grid(tmp_path, text: str) -> Path:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


HEADER = "turntable_az_deg,turntable_el_deg,readout_az_arcsec\n"


@pytest.mark.parametrize(
    ("make_argv", "needle"),
    [
        (lambda d: [str(d / "nope.csv")], "no such file"),
        (lambda d: [str(_bad_grid(d, "turntable_az_deg,turntable_el_deg,readout_az\n0,0,1\n"))],
         "has no unit"),
        (lambda d: [str(_bad_grid(d, HEADER + "0,0,nan\n5,0,1\n"))], "empty cell"),
        (lambda d: [str(_bad_grid(d, HEADER + "0,0,1\n5,0,2\n")), "--free",
                    "platform_el_tilt_y,platform_az_tilt_y,ac_zero_az"], "usable readouts"),
        (lambda d: ["--free", "wobble"], "unknown terms"),
        (lambda d: ["--fix", "mount_x"], "--fix"),
        (lambda d: ["--model", "tpoint"], "TPOINT run"),
        (lambda d: ["--terms", "IA"], "--terms"),
        (lambda d: ["--max-steps", "0"], "--max-steps"),
        (lambda d: [str(_bad_grid(d, HEADER + "0,0,1\n")), "--format", "tpoint"], "line"),
    ],
)  # fmt: skip
def test_bad_input_exit_2_one_line_no_files(tmp_path, capsys, make_argv, needle):
    out = tmp_path / "out"
    assert main(["fit", *make_argv(tmp_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert needle in err
    assert not [p for p in out.rglob("*")] if out.exists() else True


def test_help_explains_every_option_with_units(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["fit", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for option in ("--format", "--model", "--setup", "--free", "--fix", "--terms", "--robust",
                   "--sigma-arcsec", "--solver", "--out"):  # fmt: skip
        assert option in text
    assert "arcsec" in text and "--max-steps" not in text


def test_out_that_is_a_file_is_bad_input(tmp_path, capsys):
    (tmp_path / "taken").write_text("keep me")
    assert main(["fit", "--out", str(tmp_path / "taken")]) == 2
    assert "must be a folder" in capsys.readouterr().err
    assert (tmp_path / "taken").read_text() == "keep me"
