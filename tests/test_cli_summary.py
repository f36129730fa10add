"""The terminal summary after every command: the numbers of the result files, ``--json`` and
``--quiet``."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from isp_jax.cli import SUBCOMMANDS, main
from isp_jax.report.summary import fit_summary, render_summary, summary_json

MMT_RUN = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _run(capsys, argv) -> tuple[int, str, str]:
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """``isp-jax fit --json`` on the embedded example: (exit code, stdout, folder)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("fit")
    buffer, errors = io.StringIO(), io.StringIO()
    with (pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(buffer),
          contextlib.redirect_stderr(errors)):  # fmt: skip
        mp.setenv("ISP_JAX_CACHE_DIR", "off")
        code = main(["fit", "--json", "--out", str(out)])
    return code, buffer.getvalue(), errors.getvalue(), out


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_command_has_quiet_or_json(command, capsys):
    with pytest.raises(SystemExit) as stop:
        main([command, "--help"])
    assert stop.value.code == 0
    usage = " ".join(capsys.readouterr().out.split())
    assert "[--quiet | --json]" in usage  # one or the other


def test_fit_json_summary_is_one_object_with_the_fit_json_numbers(example):
    code, out, err, folder = example
    assert code == 0
    summary = json.loads(out)  # the whole of stdout is one JSON object
    assert "embedded SIMULATED example" in err  # the notice went to stderr
    fit = json.loads((folder / "fit.json").read_text())
    free = {n: p for n, p in fit["parameters"].items() if p["free"]}
    assert [t["name"] for t in summary["terms"]] == list(free)
    for row in summary["terms"]:
        p = free[row["name"]]
        assert (row["value"], row["stderr"]) == (p["value"], p["stderr"])
        assert row["difference_sigma"] == fit["truth"]["difference_sigma"][row["name"]]
    assert summary["verdict"]["trusted"] is True and summary["verdict"]["reasons"] == []
    assert str(folder / "fit.json") in summary["files"]
    assert summary["report"] == str(folder / "report.md")
    after = {r["label"]: r["values"]["after"] for r in summary["statistics"] if "values" in r}
    assert after["az residual RMS"] == fit["residuals"]["az"]["after"]["rms"]


def test_fit_text_summary_shows_terms_truth_verdict_and_files(example):
    folder = example[3]
    fit = json.loads((folder / "fit.json").read_text())
    text = render_summary(fit_summary(fit, folder))
    lines = text.splitlines()
    assert lines[0].startswith("isp-jax fit: kinematic model")
    assert "(value-truth)/stderr" in text and "verdict: TRUSTED" in text
    for name, p in fit["parameters"].items():
        if p["free"]:
            row = next(line for line in lines if line.split()[:1] == [name])
            assert f"{p['value']:+.4f}" in row and f"{p['stderr']:.4f}" in row
            d = fit["truth"]["difference_sigma"][name]
            assert row.split()[-1] == f"{d:+.2f}"
    assert "fit.json" in text and lines[-1] == f"report: {folder / 'report.md'}"


def test_not_trusted_summary_lists_the_reasons(example):
    fit = json.loads((example[3] / "fit.json").read_text())
    fit["verdict"] = {"trusted": False, "reasons": ["first reason", "second reason"]}
    text = render_summary(fit_summary(fit))
    assert "verdict: NOT TRUSTED\n  - first reason\n  - second reason" in text


def test_quiet_prints_nothing_on_stdout(tmp_path, capsys):
    code, out, err = _run(capsys, ["fit", "--quiet", "--out", str(tmp_path / "q")])
    assert code == 0 and out == "" and err == ""
    assert (tmp_path / "q" / "fit.json").is_file()


def test_pointing_run_summary_has_sky_statistics_and_the_selected_terms(tmp_path, capsys):
    argv = ["fit", str(MMT_RUN), "--terms", "stepwise:IA,IE", "--harmonic-order", "1",
            "--out", str(tmp_path / "run")]  # fmt: skip
    code, out, _ = _run(capsys, argv)
    fit = json.loads((tmp_path / "run" / "fit.json").read_text())
    # harmonics to order 1 only: the selection predicts a little worse out of sample than
    # the standard terms (nested LOO 0.998 against 0.988 arcsec), within noise by the paired
    # test of the same stars' errors: a note, not a verdict reason
    assert code == 0 and fit["nested_loo_rms_arcsec"] > fit["standard_loo_rms_arcsec"]
    assert not fit["worse_beyond_noise"] and "only within noise" in out
    assert f"(nested LOO), the standard terms to {fit['standard_loo_rms_arcsec']:.4g}" in out
    for key, label in (("sky_rms_arcsec", "sky RMS"), ("popn_sd_arcsec", "popn SD")):
        line = next(x for x in out.splitlines() if x.strip().startswith(label))
        assert f"{fit[key]:.4g} arcsec" in line
    assert f"selected terms (--terms auto): {', '.join(fit['selected_terms'])}" in out


def test_summary_json_is_strict():
    summary = {"command": "x", "headline": "h", "statistics": [
        {"label": "a", "value": math.nan, "unit": ""}]}  # fmt: skip
    assert (
        json.loads(json.dumps(summary_json(summary), allow_nan=False))["statistics"][0]["value"]
        is None
    )


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_simulate_sweep_and_the_model_commands_print_json(tmp_path, capsys):
    grid = tmp_path / "g.csv"
    code, out, _ = _run(capsys, ["simulate", "--noise-arcsec", "1", "--json", "--out",
                                 str(grid)])  # fmt: skip
    simulated = json.loads(out)
    assert code == 0 and simulated["files"] == [str(grid)] and simulated["command"] == "simulate"
    code, out, _ = _run(capsys, ["sweep", "--omega=-10:10:5", "--alpha=-5:5:3", "--json",
                                 "--out", str(tmp_path / "sw")])  # fmt: skip
    swept = {s["label"]: s["value"] for s in json.loads(out)["statistics"]}
    surface = np.load(tmp_path / "sw" / "sweep.npz")["surface"]
    assert swept == {"minimum": float(surface.min()), "maximum": float(surface.max())}
    fit_dir = tmp_path / "fit"
    assert main(["fit", str(grid), "--quiet", "--out", str(fit_dir)]) == 0
    model = str(fit_dir / "model.json")
    code, out, _ = _run(capsys, ["apply", model, str(grid), "--json", "--out",
                                 str(tmp_path / "ap")])  # fmt: skip
    applied = json.loads((tmp_path / "ap" / "apply.json").read_text())
    rows = {s["label"]: s for s in json.loads(out)["statistics"]}
    assert rows["az residual RMS"]["values"]["after"] == applied["residuals"]["az"]["after"]["rms"]
    code, out, _ = _run(capsys, ["predict", model, "--grid=-5:5:5,-5:5:5", "--json", "--out",
                                 str(tmp_path / "p.csv")])  # fmt: skip
    predicted = {s["label"]: s["value"] for s in json.loads(out)["statistics"]}
    assert code == 0 and predicted["poses"] == 9
    targets = tmp_path / "targets.csv"
    targets.write_text("target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
                       "0,0,10,-10\n0,95,0,0\n", encoding="utf-8")  # fmt: skip
    code, out, err = _run(capsys, ["correct", model, "--targets", str(targets), "--json",
                                   "--out", str(tmp_path / "c.csv")])  # fmt: skip
    corrected = {s["label"]: s["value"] for s in json.loads(out)["statistics"]}
    assert code == 3 and "not reached" in err  # row 2 is no target
    assert corrected["targets solved"] == 1 and corrected["targets not reached"] == 1
