"""``isp-jax sample A.dat B.dat ...``: the hierarchical model of several real MMT nights,
end to end, and its refusals of bad input."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.apply import load_model
from isp_jax.cli import main
from isp_jax.data import example_grid_path, load_input
from isp_jax.selection.nights import HIERARCHICAL_STEPS, fit_night

DATA = Path(__file__).parent / "data"
MMT = sorted(DATA.glob("mmt_raw_*.dat"))


@pytest.mark.slow
def test_sample_of_three_mmt_nights_writes_posterior_and_unseen_night_model(tmp_path):
    out = tmp_path / "hier"
    # the shared-noise model (one noise for every night: its contract below)
    args = ["sample", *map(str, MMT[:3]), "--steps", "8000", "--noise", "shared"]
    assert main([*args, "--out", str(out)]) == 0
    result = json.loads((out / "posterior.json").read_text())
    assert result["kind"] == "tpoint_hierarchical" and result["verdict"]["trusted"]
    assert {"population", "noise", "nights", "unseen_night", "diagnostics"} <= set(result)
    for k, path in enumerate(MMT[:3]):  # 80+ stars a night: little shrinkage of IA, IE
        own = fit_night(load_input(path, None, setup="altaz")).terms()
        for term in ("IA", "IE"):
            got = result["nights"][k]["terms"][term]
            assert abs(got["median"] - own[term]) < 1.0, (path.name, term)
            assert got["ci95"][0] < got["median"] < got["ci95"][1]
    ia = result["population"]["IA"]["mean"]
    assert ia["ci95"][0] < ia["median"] < ia["ci95"][1]
    for name in ("model.json", "model.mod"):  # the unseen night's model, readable by apply
        model = load_model(out / name)
        assert model.names == tuple(result["terms"]) and model.covariance.shape == (8, 8)
        stderr = [result["unseen_night"]["terms"][t]["stderr"] for t in model.names]
        np.testing.assert_allclose(np.sqrt(np.diag(model.covariance)), stderr, rtol=1e-3)
    # model.mod's sky RMS is not 0: it reads back as the unseen night's noise of model.json
    mod = load_model(out / "model.mod")
    assert mod.noise["sigma_arcsec"] == pytest.approx(
        json.loads((out / "model.json").read_text())["noise"]["sigma_arcsec"], rel=1e-3
    )
    saved = json.loads((out / "model.json").read_text())  # the noise contract
    pop = saved["noise"]["population"]
    assert saved["noise"]["statistic"] == "population" and pop["n_nights"] == 3
    assert (
        saved["sigma_arcsec"]
        == saved["noise"]["sigma_arcsec"]
        == pytest.approx(np.exp(pop["log_sigma_mean"]))
    )
    noise = result["nights"][0]["noise_arcsec"]  # shared: every night's, about 0.8"
    assert noise["ci95"][0] < saved["sigma_arcsec"] < noise["ci95"][1]
    chain = np.load(out / "chain.npz")
    assert chain["draws"].shape[1] == len(chain["draw_names"]) == 8 + 8 + 1
    unseen = json.loads((out / "unseen_night.json").read_text())
    assert unseen["terms"]["TF"]["ci95"][0] < unseen["terms"]["TF"]["median"]
    assert unseen["terms"]["IA"]["sd"] > result["population"]["IA"]["mean"]["sd"]
    for name in ("report.md", "report.html", "nights.png"):
        assert (out / name).stat().st_size > 0
    refreshed = tmp_path / "refreshed"  # the unseen night's model refreshed on the fourth night
    assert main(["fit", str(MMT[3]), "--from", str(out / "model.json"), "--refit", "IA,IE",
                 "--out", str(refreshed)]) in (0, 3)  # fmt: skip
    assert (refreshed / "fit.json").is_file()


@pytest.mark.parametrize(
    "extra",
    [["--fix", "NPAE=1"], ["--sampler", "nuts"], ["--walkers", "0"], ["--terms", "auto"],
     ["--model", "kinematic"], ["--burn", "9000"], ["--sigma-arcsec", "1"],
     ["--steps", "100", "--max-steps", "50"]],
)  # fmt: skip
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, extra):
    out = tmp_path / "bad"
    assert main(["sample", *map(str, MMT[:2]), *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_grid_among_nights_is_refused(tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["sample", str(MMT[0]), str(example_grid_path()), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "paper_grid_simulated.csv" in err
    assert not out.exists()


@pytest.mark.slow
def test_validate_has_a_hierarchical_row_per_held_out_night(tmp_path):
    out = tmp_path / "v.json"
    assert main(["validate", *map(str, MMT[2:]), "--refresh", "5", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = [r for r in result["rows"] if r["model"] == "hierarchical"]
    assert [r["held_out"] for r in rows] == [p.stem for p in MMT[2:]]
    assert all(r["converged"] and 0 <= r["inside_95"] <= 1 for r in rows)
    assert all(r["steps"] >= HIERARCHICAL_STEPS for r in rows)
    assert all(r["noise_from"] == "shared by the nights" for r in rows)
    single = [r for r in result["rows"] if r["model"].startswith("night ")]
    assert all(r["noise_from"] == "refresh stars" and r["noise_dof"] == 8 for r in single)
    means = {m["model"]: m for m in result["summary"]}
    assert means["hierarchical"]["excluded"] == [] and means["hierarchical"]["n_nights"] == 2


def test_several_night_options_are_refused_for_one_run(tmp_path, capsys):
    out = tmp_path / "bad"
    assert main(["sample", str(MMT[0]), "--noise", "shared", "--out", str(out)]) == 2
    assert "several nights" in capsys.readouterr().err and not out.exists()
