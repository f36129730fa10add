"""The grid-side and model-use commands both ways: the CLI and ``isp_jax.workflows.X.run``.

For design, apply, predict, correct, export, sweep and simulate (those on a fitted model
in the slow tier: a fit and the compiles of the model's verbs), ``isp_jax.cli.main([...])``
(in-process) and ``workflows.X.run(...).write(D)`` must write the same files with the same
numbers in every JSON, CSV and npz (PNG bytes, HTML with its embedded figures and the
manifest's times and hashes aside), and refuse the same out-of-bounds values of every
bounded option with the same message (:data:`isp_jax._arguments.BOUNDS`).
"""

import ast
import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from isp_jax import build_problem, fit, workflows
from isp_jax._arguments import bound_of
from isp_jax.apply.model import CalibrationModel
from isp_jax.cli import _build_parser, main
from isp_jax.cli.validation import _subparser
from isp_jax.data import write_grid
from isp_jax.errors import InputError
from isp_jax.report.summary import summary_json
from isp_jax.simulate import simulate_grid

ROOT = Path(__file__).parent.parent / "isp_jax"

TRUTH = {"ac_zero_az": -30.0, "ac_zero_el": 40.0, "platform_el_tilt_y": 50.0}
#: keys whose values differ between two writes of the same result (when, and file hashes)
VOLATILE = {"time", "sha256", "written", "isp_jax_output"}


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A fitted model.json, the grid it was fitted to and a targets CSV."""
    folder = tmp_path_factory.mktemp("inputs")
    az, el = np.meshgrid(np.arange(-20.0, 21.0, 10.0), np.arange(-20.0, 11.0, 10.0))
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=5,
                         poses=(np.deg2rad(az.ravel()), np.deg2rad(el.ravel())))  # fmt: skip
    write_grid(folder / "grid.csv", grid, setup="paper")
    CalibrationModel.from_fit(fit(build_problem(grid))).save(folder / "model.json")
    (folder / "targets.csv").write_text(
        "target_az_deg,target_el_deg,turntable_az_deg,turntable_el_deg\n"
        "0.5,-0.2,5,-10\n-0.3,0.1,-10,0\n"
    )
    return folder


def _cells(text: str) -> list[list[str]]:
    rows = [line for line in text.splitlines() if not line.startswith("# isp-jax-output:")]
    return list(csv.reader(io.StringIO("\n".join(rows))))


def _same_cell(a: str, b: str) -> bool:
    try:
        x, y = float(a), float(b)
    except ValueError:
        return a == b
    return math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-9) or (math.isnan(x) and math.isnan(y))


def _same_json(a, b, where=""):
    if isinstance(a, dict) and isinstance(b, dict):
        keys = set(a) - VOLATILE
        assert keys == set(b) - VOLATILE, where
        for k in keys:
            _same_json(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_json(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), (where, a, b)
    else:
        assert a == b, (where, a, b)


def _assert_same_file(cli, api):
    if cli.suffix == ".json":
        _same_json(json.loads(cli.read_text()), json.loads(api.read_text()), cli.name)
    elif cli.suffix == ".csv":
        a, b = _cells(cli.read_text()), _cells(api.read_text())
        assert len(a) == len(b) and all(len(x) == len(y) for x, y in zip(a, b, strict=True))
        bad = [(i, x, y) for i, (r, s) in enumerate(zip(a, b, strict=True))
               for x, y in zip(r, s, strict=True) if not _same_cell(x, y)]  # fmt: skip
        assert not bad, (cli.name, bad[:3])
    elif cli.suffix == ".npz":
        with np.load(cli) as x, np.load(api) as y:
            assert set(x.files) == set(y.files)
            for k in x.files:
                if x[k].dtype.kind in "fc":
                    np.testing.assert_allclose(x[k], y[k], rtol=1e-12, err_msg=k)
                else:
                    assert np.array_equal(x[k], y[k]), k
    elif cli.suffix in (".md", ".py"):
        assert cli.read_text() == api.read_text(), cli.name


def _files(path):
    if path.is_file():
        return [path]
    return sorted(p for p in path.rglob("*") if p.is_file())


def _both_ways(tmp_path, capsys, argv, workflow, kwargs, name, code=0):
    cli_out, api_out = tmp_path / "cli" / name, tmp_path / "api" / name
    assert main([*argv, "--out", str(cli_out), "--json"]) == code, capsys.readouterr().err
    printed = json.loads(capsys.readouterr().out)
    result = workflow.run(**kwargs)
    written = result.write(api_out)
    # the same summary, but for where the files are
    summary = summary_json(result.summary(written))
    for key in ("files", "report"):
        assert (key in printed) == (key in summary)
        printed.pop(key, None), summary.pop(key, None)
    _same_json(printed, summary, "summary")
    cli_files, api_files = _files(cli_out), _files(written)
    assert [p.relative_to(cli_out.parent) for p in cli_files] == [
        p.relative_to(api_out.parent) for p in api_files
    ]
    for a, b in zip(cli_files, api_files, strict=True):
        _assert_same_file(a, b)
    return result, api_out


def test_simulate_both_ways(tmp_path, capsys):
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps(TRUTH))
    argv = ["simulate", "--grid", "-10:10:10,-10:0:10", "--truth", str(truth),
            "--noise-arcsec", "2", "--seed", "4"]  # fmt: skip
    kwargs = dict(grid="-10:10:10,-10:0:10", truth=str(truth), noise_arcsec=2.0, seed=4)
    result, out = _both_ways(tmp_path, capsys, argv, workflows.simulate, kwargs, "g.csv")
    assert result.to_json()["n_poses"] == 6 and result.failure(out) is None
    # written stamped from Python too: a second write replaces it
    assert result.write(out) == out


def test_sweep_both_ways(tmp_path, capsys):
    argv = ["sweep", "--quantity", "eta", "--grid", "-10:10:5,-10:10:10"]
    kwargs = dict(quantity="eta", grid="-10:10:5,-10:10:10")
    result, _ = _both_ways(tmp_path, capsys, argv, workflows.sweep, kwargs, "s")
    assert np.asarray(result.to_json()["surface"]).shape == (3, 5)


@pytest.mark.slow  # a fit, then compiling the model's verbs
def test_predict_both_ways(tmp_path, capsys, inputs):
    model = str(inputs / "model.json")
    argv = ["predict", model, "--grid", "-10:10:10,-10:0:10"]
    kwargs = dict(model=model, grid="-10:10:10,-10:0:10")
    result, _ = _both_ways(tmp_path, capsys, argv, workflows.predict, kwargs, "p.csv")
    assert len(result.to_json()["columns"]["error_az_arcsec"]) == 6


@pytest.mark.slow  # a fit, then compiling the model's verbs
def test_correct_both_ways(tmp_path, capsys, inputs):
    model, targets = str(inputs / "model.json"), str(inputs / "targets.csv")
    argv = ["correct", model, "--targets", targets]
    kwargs = dict(model=model, targets=targets)
    result, out = _both_ways(tmp_path, capsys, argv, workflows.correct, kwargs, "c.csv")
    assert list(result.status) == ["ok", "ok"] and result.failure(out) is None


@pytest.mark.slow  # a fit, then compiling the model's verbs
def test_export_both_ways(tmp_path, capsys, inputs):
    model = str(inputs / "model.json")
    argv = ["export", model, "--grid=-10:10:10,-10:0:10"]
    kwargs = dict(model=model, grid="-10:10:10,-10:0:10")
    result, _ = _both_ways(tmp_path, capsys, argv, workflows.export, kwargs, "e")
    assert result.to_json()["nodes"]["n"] == 6


@pytest.mark.slow  # a fit, then compiling the model's verbs
def test_apply_both_ways(tmp_path, capsys, inputs):
    model, data = str(inputs / "model.json"), str(inputs / "grid.csv")
    result, out = _both_ways(tmp_path, capsys, ["apply", model, data], workflows.apply,
                             dict(model=model, data=data), "a")  # fmt: skip
    assert result.to_json()["check"]["verdict"] in ("holds", "undetermined")
    assert result.failure(out) is None


@pytest.mark.slow
def test_design_both_ways(tmp_path, capsys):
    argv = ["design", "--n-poses", "8", "--restarts", "2", "--envelope", "-20:20,-20:10"]
    kwargs = dict(n_poses=8, restarts=2, envelope="-20:20,-20:10")
    result, out = _both_ways(tmp_path, capsys, argv, workflows.design, kwargs, "d")
    assert result.to_json()["n_poses"] == 8 and result.summary(out)["command"] == "design"


# ---------------------------------------------------------------- one table of bounds

#: each command's CLI arguments and workflow keywords that need a value
BASE = {
    "design": (["--n-poses", "8"], {"n_poses": 8}),
    "apply": (["m.json", "d.csv"], {"model": "m.json", "data": "d.csv"}),
    "predict": (["m.json", "--grid", "paper"], {"model": "m.json", "grid": "paper"}),
    "correct": (["m.json", "--targets", "t.csv"], {"model": "m.json", "targets": "t.csv"}),
    "export": (["m.json"], {"model": "m.json"}),
    "simulate": ([], {}),
    "sweep": ([], {}),
}
FILE_OUT = ("predict", "correct", "simulate")


def _out_of_bounds():
    """(command, flag, dest, value) for every bounded option: values above and below its
    bound, and an open bound's end itself."""
    cases = []
    for command in BASE:
        parser = _subparser(_build_parser([command]), command)
        for action in parser._actions:
            bound = bound_of(action.dest, command) if action.option_strings else None
            if bound is None:
                continue
            kind = int if bound.integer else float
            values = [kind(bound.high + 1 if bound.integer else 2 * bound.high + 1)]
            values.append(kind(bound.low if bound.above else bound.low - 1))
            values += [kind(bound.high)] if bound.below else []
            cases += [(command, action.option_strings[-1], action.dest, v) for v in values]
    return cases


CASES = _out_of_bounds()


def test_every_bounded_option_of_these_commands_is_checked():
    assert {(c, d) for c, _, d, _ in CASES} >= {
        ("design", "n_poses"), ("design", "restarts"), ("design", "noise_arcsec"),
        ("apply", "alpha"), ("predict", "latitude_deg"), ("simulate", "seed"),
        ("sweep", "chunk"), ("export", "latitude_deg"),
    }  # fmt: skip


@pytest.mark.parametrize(("command", "flag", "dest", "value"), CASES,
                         ids=[f"{c}-{d}-{v}" for c, _, d, v in CASES])  # fmt: skip
def test_the_cli_and_the_workflow_refuse_the_same_values(command, flag, dest, value, tmp_path,
                                                         capsys):  # fmt: skip
    argv, kwargs = BASE[command]
    out = tmp_path / ("o.csv" if command in FILE_OUT else "o")
    assert main([command, *argv, f"{flag}={value}", "--out", str(out)]) == 2
    said = capsys.readouterr().err.strip()
    with pytest.raises(InputError) as refused:
        getattr(workflows, command).run(**kwargs | {dest: value})
    assert said == f"isp-jax {command}: error: {refused.value}"
    assert not out.exists()


# ---------------------------------------------------------------- a thin shell

#: what writes or stages a file
WRITERS = {"open", "staged_output_dir", "atomic_write_text", "atomic_write_json", "atomic_file",
           "write_residuals", "write_grid", "savez", "write_text", "write_bytes", "mkdir",
           "print_summary"}  # fmt: skip


@pytest.mark.parametrize("command", sorted(BASE))
def test_the_cli_module_writes_nothing_itself(command):
    """The command's CLI module parses and hands the result to ``finish``: it opens, stages
    and writes no file and prints no summary of its own."""
    tree = ast.parse((ROOT / "cli" / f"{command}.py").read_text(encoding="utf-8"))
    called = {getattr(n.func, "id", getattr(n.func, "attr", None))
              for n in ast.walk(tree) if isinstance(n, ast.Call)}  # fmt: skip
    assert not called & WRITERS
    assert "finish" in called


@pytest.mark.parametrize(
    ("call", "dest", "value"),
    [
        ("simulate", "noise_arcsec", 36_000.5),
        ("simulate", "seed", 2**32),
        ("design", "restarts", 1_001),
        ("design", "n_poses", 2_001),
    ],
)
def test_the_library_below_the_workflows_refuses_beyond_the_one_table(call, dest, value):
    """simulate_grid and design (called directly, not through a workflow) refuse exactly
    what BOUNDS refuses: one value past the table's end, while the end itself is admitted."""
    from isp_jax._arguments import BOUNDS
    from isp_jax.design.plan import design
    from isp_jax.errors import InputError
    from isp_jax.simulate import simulate_grid

    assert not BOUNDS[dest].admits(value)
    function = simulate_grid if call == "simulate" else design
    with pytest.raises(InputError, match=dest):
        function(**{dest: value})
