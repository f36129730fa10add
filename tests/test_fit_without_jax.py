"""A linear TPOINT fit never imports JAX, and numpy gives JAX's numbers.

``isp-jax fit RUN --out D`` (default terms) runs in a process that never imports JAX nor
the grid machinery (:data:`GRID_MACHINERY`: the kinematic and paper kinds, the grids'
problems, the grid type and its CSV format, the kinematic chain); the
fit's fit.json equals, to 1e-9 relative, the fit of the same run through the JAX path (the
residuals by their compiled program, the envelope by the compiled prediction; in the slow
tier the optimistix solve and the Jacobian by ``jacfwd`` too), and its model.mod is that
path's byte for byte. The
numpy prediction of a TPOINT model (the envelope's) matches the compiled one with held
terms and harmonics; a problem's numpy residuals match its compiled program's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isp_jax import workflows
from isp_jax.apply import prediction
from isp_jax.apply.model import CalibrationModel
from isp_jax.build import build_problem
from isp_jax.data import load_input
from isp_jax.fitting import single
from isp_jax.kinds import run as run_layout
from isp_jax.kinds import tpoint
from isp_jax.report import pointing

RUN = "tests/data/auxtel_20220406.dat"
ROOT = Path(__file__).resolve().parents[1]

#: what a fit of a run needs none of: JAX and its libraries, and the grid machinery
JAX = ("jax", "jaxlib", "optimistix", "equinox", "scipy")
GRID_MACHINERY = ("isp_jax.kinds.kinematic", "isp_jax.kinds.paper", "isp_jax.kinds.grid",
                  "isp_jax.kinds.mounts", "isp_jax.io.grid", "isp_jax.io.grid_csv",
                  "isp_jax.io.angle_text", "isp_jax.models.chain")  # fmt: skip

#: the command in a fresh process, then which of ``sys.argv``'s modules it imported (one
#: JSON line on stdout)
_RUNNER = """
import json, sys
from isp_jax.cli import main
code, watched = main(sys.argv[2:]), sys.argv[1].split(",")
print(json.dumps({"code": code, "loaded": [m for m in watched if m in sys.modules]}))
"""


def _jax_path(monkeypatch, *, iterative: bool) -> None:
    """Every evaluation through JAX: compiled residuals and prediction; with ``iterative``
    the optimistix solve too (the closed form turned off)."""
    plain = run_layout.run_problem
    monkeypatch.setattr(tpoint, "run_problem",
                        lambda *a, **k: plain(*a, **{**k, "array_api": False}))  # fmt: skip
    if iterative:
        monkeypatch.setattr(single, "_is_linear", lambda problem: False)
    monkeypatch.setattr(prediction, "_plain", lambda model: None)


def _numbers(tree, path=""):
    """Every number of a JSON tree by its path (booleans and strings left out)."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _numbers(value, f"{path}/{key}")
    elif isinstance(tree, list):
        for k, value in enumerate(tree):
            yield from _numbers(value, f"{path}[{k}]")
    elif isinstance(tree, int | float) and not isinstance(tree, bool):
        yield path, float(tree)


def test_cli_fit_of_a_run_imports_neither_jax_nor_the_grid_machinery(tmp_path):
    """The whole command, report and figures included, in a fresh process."""
    out = tmp_path / "fit"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ISP_JAX_FIGURE_WORKERS": "1"}
    watched = ",".join(JAX + GRID_MACHINERY)
    done = subprocess.run([sys.executable, "-c", _RUNNER, watched, "fit", RUN, "--out",
                           str(out), "--quiet"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report == {"code": 0, "loaded": []}, done.stderr[-2000:]
    assert {"fit.json", "model.mod", "report.md", "envelope.svg"} <= {p.name for p in out.iterdir()}


def _fitted(monkeypatch, folder: Path, *, jax: bool, iterative: bool = False):
    """The fit of the run and its model.mod in ``folder``: numpy's, or through JAX."""
    if jax:
        _jax_path(monkeypatch, iterative=iterative)
    monkeypatch.setattr(pointing, "_figures", lambda run, p, out_dir: {})
    result = workflows.fit.run(RUN)
    folder.mkdir()
    pointing.render_pointing(folder, result.fit, result.source, result.pointing)
    monkeypatch.undo()
    return dict(_numbers(result.to_json())), (folder / "model.mod").read_bytes()


def _assert_same(ours: dict, theirs: dict) -> None:
    """The same numbers to 1e-9 relative (the residual means, zero by construction, to
    1e-9 of the residuals' RMS); the solver's step count aside (1 for the closed form)."""
    assert ours.keys() == theirs.keys()
    scale = 1e-9 * theirs["/residuals/az/after/rms"]

    def differ(a, b):
        return abs(a - b) > 1e-9 * max(abs(a), abs(b)) + scale

    bad = {
        k: (ours[k], theirs[k]) for k in ours if k != "/iterations" and differ(ours[k], theirs[k])
    }
    assert not bad


def test_the_numpy_fit_gives_the_compiled_programs_fit_json_and_model_mod(tmp_path, monkeypatch):
    """Against the compiled residuals and the compiled prediction (the closed-form solve)."""
    ours, ours_mod = _fitted(monkeypatch, tmp_path / "numpy", jax=False)
    theirs, theirs_mod = _fitted(monkeypatch, tmp_path / "jax", jax=True)
    _assert_same(ours, theirs)
    assert ours_mod == theirs_mod


@pytest.mark.slow
def test_the_numpy_fit_gives_the_iterative_jax_fits_numbers(tmp_path, monkeypatch):
    """Against everything of JAX: the compiled residuals and prediction, optimistix's
    Levenberg-Marquardt solve and the Jacobian by ``jacfwd`` (compiles: slow tier)."""
    ours, ours_mod = _fitted(monkeypatch, tmp_path / "numpy", jax=False)
    theirs, theirs_mod = _fitted(monkeypatch, tmp_path / "jax", jax=True, iterative=True)
    _assert_same(ours, theirs)
    assert ours_mod == theirs_mod


def test_the_numpy_prediction_of_a_tpoint_model_is_the_compiled_ones():
    run = load_input(RUN)
    problem = build_problem(run, model="tpoint", free=["IA", "IE", "CA", "AN", "HASA2", "HECE"],
                            fixed={"TF": 4.0, "NPAE": -7.0})  # fmt: skip
    model = CalibrationModel.from_fit(single.fit(problem))
    az, el = np.meshgrid(np.linspace(0.0, 2 * np.pi, 25), np.radians(np.linspace(5, 85, 17)))
    commands = {"az": az.ravel(), "el": el.ravel()}
    assert prediction._plain(model) is not None
    ours = prediction.predict(model, commands, uncertainty=True, method="linear")
    compiled = prediction._plain
    try:
        prediction._plain = lambda model: None
        theirs = prediction.predict(model, commands, uncertainty=True, method="linear")
    finally:
        prediction._plain = compiled
    for name in ("readout_az", "readout_el"):
        np.testing.assert_allclose(getattr(ours, name), getattr(theirs, name), rtol=0, atol=1e-15)
    for name in ("error_az", "error_el", "sd_az", "sd_el"):
        a, b = getattr(ours, name), getattr(theirs, name)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b)))


@pytest.mark.parametrize("terms", [None, "IA,IE,=CA,HASA2,IA:time"])
def test_a_tpoint_problems_numpy_residuals_are_its_compiled_programs(terms):
    run = load_input(RUN)
    if terms and "time" not in getattr(run, "covariates", {}):
        terms = "IA,IE,=CA,HASA2"
    problem = tpoint.tpoint_problem(run, terms, fixed={"CA": 12.5} if terms else None)
    theta = np.random.default_rng(3).normal(scale=30.0, size=problem.n_params)
    assert problem.array_api
    ours = problem.residuals(theta)
    assert isinstance(ours, np.ndarray)
    compiled = np.asarray(tpoint.dataclasses.replace(problem, array_api=False).residuals(theta))
    np.testing.assert_allclose(ours, compiled, rtol=0, atol=1e-12 * np.max(np.abs(compiled)))
