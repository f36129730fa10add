"""``isp_jax.calibrate``: the library runs what ``isp-jax fit`` runs, with the same result.

The library and the command line are compared on the embedded example grid and on a real
TPOINT run (the MMT run of tests/data, with outlier rejection and refit); the truth
comparison is checked against its definition, the ``--setup`` hint on a custom setup.
"""

import ast
import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import isp_jax
from isp_jax.cli import main
from isp_jax.data import parse_grid_spec, write_grid
from isp_jax.errors import InputError, NotTrustedError
from isp_jax.simulate import simulate_grid
from isp_jax.workflows.fit import calibrate, recorded_truth

DATA = Path(__file__).parent / "data"
MMT_RUN = DATA / "mmt_k_and_e_20210821.dat"
STANDARD = "IA,IE,NPAE,CA,AN,AW,TF,TX"
CLI = Path(isp_jax.__file__).parent / "cli"


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _both(tmp_path_factory, argv: list[str], source, **options):
    """fit.json of ``isp-jax fit ARGV`` and of ``calibrate(source, **options)``, and the
    library's result without an output folder."""
    cli_out, lib_out = tmp_path_factory.mktemp("cli"), tmp_path_factory.mktemp("lib")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ISP_JAX_CACHE_DIR", "off")
        code = main(["fit", *argv, "--quiet", "--out", str(cli_out)])
        written = calibrate(source, out=lib_out, **options)
        in_memory = calibrate(source, **options)
    cli_json = json.loads((cli_out / "fit.json").read_text())
    return code, cli_json, written, in_memory


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    return _both(tmp_path_factory, [], None)


@pytest.fixture(scope="module")
def mmt(tmp_path_factory):
    argv = [str(MMT_RUN), "--terms", STANDARD, "--reject", "1.9"]
    return _both(tmp_path_factory, argv, MMT_RUN, terms=STANDARD, reject=1.9)


def _same_numbers(a: dict, b: dict) -> None:
    """The fitted terms, standard errors, residual statistics and verdict agree."""
    assert a["parameters"].keys() == b["parameters"].keys()
    for name, p in a["parameters"].items():
        q = b["parameters"][name]
        assert p["free"] == q["free"] and p["unit"] == q["unit"]
        scale = p["stderr"] or 1.0
        assert q["value"] == pytest.approx(p["value"], abs=1e-6 * scale), name
        if p["stderr"] is not None:
            assert q["stderr"] == pytest.approx(p["stderr"], rel=1e-6), name
    for channel, stages in a["residuals"].items():
        for stage, stats in stages.items():
            assert b["residuals"][channel][stage]["rms"] == pytest.approx(stats["rms"], rel=1e-6)
    assert a["verdict"] == b["verdict"] and a["converged"] == b["converged"]
    assert a["residual_variance"] == pytest.approx(b["residual_variance"], rel=1e-6)


def test_library_and_cli_give_the_same_fit_json_on_the_example(example):
    code, cli_json, written, in_memory = example
    assert code == 0 and written.trusted and written.embedded_example
    _same_numbers(cli_json, written.fit_json)
    _same_numbers(cli_json, in_memory.fit_json)
    assert in_memory.out is None and in_memory.files() == []
    names = {p.name for p in written.files()}
    assert {"fit.json", "report.md", "report.html", "model.json"} <= names
    # the embedded example is compared with its own truth, as the CLI does
    assert cli_json["truth"] == written.fit_json["truth"] == in_memory.fit_json["truth"]


def test_library_and_cli_give_the_same_fit_json_on_a_tpoint_run_with_rejection(mmt):
    code, cli_json, written, in_memory = mmt
    assert code == 0 and written.rejected  # two stars of this run lie beyond 1.9 popn SD (2.0, 2.2)
    _same_numbers(cli_json, written.fit_json)
    _same_numbers(cli_json, in_memory.fit_json)
    for key in ("sky_rms_arcsec", "popn_sd_arcsec", "n_stars"):
        assert in_memory.fit_json[key] == pytest.approx(cli_json[key], rel=1e-9), key
    lines = [s["line"] for s in cli_json["rejected"]["stars"]]
    assert lines == [s["line"] for s in written.rejected] == [s["line"] for s in in_memory.rejected]
    # the refit is of the run without the rejected stars: they are masked in the result
    masked_lines = set(np.asarray(written.source.lines)[np.asarray(written.source.masked)])
    assert set(lines) <= masked_lines
    assert cli_json["n_stars"] == 80 - len(lines)


def test_difference_in_sigma_is_value_minus_truth_over_stderr(example):
    fit_json = example[2].fit_json
    truth = fit_json["truth"]["truth_arcsec"]
    for name, d in fit_json["truth"]["difference_sigma"].items():
        p = fit_json["parameters"][name]
        assert d == pytest.approx((p["value"] - truth.get(name, 0.0)) / p["stderr"], rel=1e-12)
        assert abs(d) < 4.0, name  # the example's noise is what its truth file states


def test_truth_auto_reads_the_comment_simulate_writes(tmp_path, capsys):
    truth = {"ac_zero_az": -40.0, "platform_el_tilt_y": 90.0}
    grid = simulate_grid(truth_arcsec=truth, noise_arcsec=1.0, seed=3,
                         poses=parse_grid_spec("-20:20:10,-20:10:10"))  # fmt: skip
    path = write_grid(tmp_path / "g.csv", grid)
    assert recorded_truth(grid.comments) == truth
    # the simulation's truth is of the chain's terms: the kinematic model's (a paper-model
    # fit has none of them, and its truth would be refused)
    result = calibrate(path, truth="auto", out=tmp_path / "fit")
    assert result.truth == truth and "comment" in result.truth_source
    assert (
        json.loads((tmp_path / "fit" / "fit.json").read_text())["truth"] == result.fit_json["truth"]
    )
    assert "(value − truth)/stderr" in (tmp_path / "fit" / "report.md").read_text()
    assert result.fit_json["truth"]["difference_sigma"].keys() == set(result.fit.names)
    (tmp_path / "t.json").write_text(json.dumps({"truth_arcsec": {"az_zero": 5.0}}))
    by_file = calibrate(path, model="paper", truth=tmp_path / "t.json")
    assert by_file.truth == {"az_zero": 5.0}
    # a grid without a recorded truth: truth="auto" names the argument
    bare = write_grid(tmp_path / "bare.csv", dataclasses.replace(grid, comments=()))
    with pytest.raises(InputError, match=r"truth \(--truth\) auto"):
        calibrate(bare, model="paper", truth="auto")
    with pytest.raises(InputError, match="names terms the paper model does not have"):
        calibrate(path, model="paper", truth="auto")


def test_truth_auto_reads_an_ideal_gimbal_as_simulate_writes_it():
    """``isp-jax simulate`` without a truth records ``truth_arcsec={} (ideal)``."""
    grid = simulate_grid(noise_arcsec=1.0, seed=3)
    line = next(c for c in grid.comments if "truth_arcsec=" in c)
    assert line.rstrip().endswith("(ideal)")
    assert recorded_truth(grid.comments) == {}
    assert recorded_truth(['# simulated: truth_arcsec={"a": 1.5} (given)']) == {"a": 1.5}


def test_custom_setup_without_setup_option_gets_a_hint(tmp_path):
    setup = DATA / "yaw_pitch.toml"
    grid = simulate_grid(setup=setup, poses=parse_grid_spec("-2:2:2,-2:2:2"))
    path = write_grid(tmp_path / "yp.csv", grid, setup=setup)
    with pytest.raises(InputError, match="unknown column") as caught:
        calibrate(path)
    assert "setup=yaw_pitch" in str(caught.value) and "--setup" in str(caught.value)
    assert main(["fit", str(path), "--out", str(tmp_path / "o")]) == 2  # one line, nothing written
    assert not (tmp_path / "o").exists()
    assert calibrate(path, setup=setup, free=["ac_zero_az", "ac_zero_el"]).fit.converged


def test_library_names_the_argument_of_a_bad_value():
    with pytest.raises(InputError, match=r"max_steps \(--max-steps\)"):
        calibrate(max_steps=0)
    with pytest.raises(InputError, match=r"terms \(--terms\)"):
        calibrate(terms="IA")  # a grid has no TPOINT terms
    with pytest.raises(InputError, match=r"model \(--model\) tpoint"):
        calibrate(model="tpoint")
    with pytest.raises(InputError, match=r"terms \(--terms\) names TPOINT terms"):
        calibrate(MMT_RUN, model="kinematic", terms="IA,IE")  # not silently ignored


def test_fit_command_leaves_its_parsed_options_alone(tmp_path):
    """``--terms auto`` is resolved by the library; the parsed options stay as given."""
    from isp_jax.cli import _build_parser

    argv = ["fit", str(MMT_RUN), "--terms", "stepwise:IA,IE", "--harmonic-order", "1",
            "--harmonic-products", "--quiet", "--out", str(tmp_path / "o")]  # fmt: skip
    args = _build_parser(argv).parse_args(argv)
    before = copy.deepcopy(vars(args))
    try:  # harmonics to order 1: the selection may be judged worse out of sample (exit 3)
        assert args.func(args) == 0
    except NotTrustedError:
        pass
    assert vars(args) == before
    assert json.loads((tmp_path / "o" / "fit.json").read_text())["selected_terms"][:2] == [
        "IA",
        "IE",
    ]


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            found.add(node.module or "")
    return found


def test_the_cli_modules_are_shells():
    """sample does not borrow fit's parsers; sweep draws no plot itself; fit assigns no
    parsed option."""
    assert "isp_jax.cli.fit" not in _imports(CLI / "sample.py")
    assert not {m for m in _imports(CLI / "sweep.py") if m.startswith("matplotlib")}
    tree = ast.parse((CLI / "fit.py").read_text(encoding="utf-8"))
    assigned = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign | ast.AugAssign)
        for target in (node.targets if isinstance(node, ast.Assign) else [node.target])
        if isinstance(target, ast.Attribute) and getattr(target.value, "id", None) == "args"
    ]
    assert assigned == []


def test_calibrate_is_public():
    assert isp_jax.calibrate is calibrate
    assert isinstance(isp_jax.CalibrationResult, type)


@pytest.mark.slow
@pytest.mark.parametrize("cache", [True, False])
def test_calibrate_keeps_compiled_programs_as_the_cli_does(tmp_path, cache):
    """A library process fills the persistent cache folder the CLI uses (and leaves it
    alone with ``compile_cache=False``)."""
    import os
    import subprocess
    import sys

    folder = tmp_path / "cache"
    code = f"import isp_jax; assert isp_jax.calibrate(compile_cache={cache}).trusted"
    env = os.environ | {"ISP_JAX_CACHE_DIR": str(folder)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    files = [p for p in folder.rglob("*") if p.is_file()] if folder.exists() else []
    if not cache:
        assert files == []
        return
    assert any("exported" in p.parts for p in files)  # traced programs
    assert any("exported" not in p.parts for p in files)  # XLA executables
