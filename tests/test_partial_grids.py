"""Partial grids (issue 21): the default free set never shrinks silently.

A grid that cannot separate the default candidates (a few poses of one row, one
row, one column, a user's own gimbal) drops some of them; the kept terms then
absorb the dropped ones. Asserted here: the dropped terms are named with the
combination they cannot be separated from (verdict notes, ``fit.json``
``"dropped_terms"``, the report), and every fitted term is either within 4
standard errors of the simulated truth or the verdict is NOT trusted; where it
is not, the reason names the kept terms that are off.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import norm
from scipy.stats import t as student_t

from isp_jax.build import build_problem, default_free_choice, kinematic_candidates
from isp_jax.cli import main
from isp_jax.data import example_truth_path, parse_grid_spec
from isp_jax.fitting.single import fit
from isp_jax.fitting.verdict import CORRELATION_LIMIT, DROPPED_TERM_SCALE_ARCSEC
from isp_jax.simulate import simulate_grid

TRUTH = json.loads(example_truth_path().read_text())["truth_arcsec"]

#: the partial grids of the issue (paper setup, turntable azimuth and elevation, degrees)
ISSUE_GRIDS = {
    "3 poses of one row": "-20:20:20,0:0:5",
    "the 9-pose row at -20 deg": "-20:20:5,-20:-20:5",
    "the 7-pose column at azimuth 0": "0:0:5,-20:10:5",
}

THREE_JOINTS = """\
name = "yaw_pitch_yaw"
description = "a user's three-joint gimbal"
target = "mirror"
envelope = ["yaw", "pitch"]

[[joints]]
name = "yaw"
axis = "z"
command = "yaw"

[[joints]]
name = "pitch"
axis = "x"
command = "pitch"
range_deg = [-60, 60]

[[joints]]
name = "roll"
axis = "y"
command = "roll"
"""


def _fit(spec, seed, truth=TRUTH, setup="paper", noise=2.0):
    grid = simulate_grid(setup=setup, truth_arcsec=truth, noise_arcsec=noise, seed=seed,
                         poses=parse_grid_spec(spec))  # fmt: skip
    return fit(build_problem(grid, setup=setup))


def _off(result, truth) -> list[str]:
    """The fitted terms more than 4 standard errors from the truth.

    The standard errors are scaled by the residual variance of ``dof`` degrees of
    freedom, so "4 sigma" is the Student-t quantile of the normal 4-sigma tail
    (3.2e-5 each side): 4.0 at many dof, 5.4 at 16 (a 12-pose grid).
    """
    if result.stderr is None:
        return list(result.names)
    k = student_t.ppf(norm.sf(-4.0), result.dof)
    z = (result.value - np.array([truth.get(n, 0.0) for n in result.names])) / result.stderr
    return [n for n, zi in zip(result.names, z, strict=True) if not abs(zi) < k]


def _recovered_or_not_trusted(result, truth) -> None:
    off = _off(result, truth)
    assert not off or not result.verdict.trusted, (off, result.verdict.reasons)


@pytest.mark.parametrize("spec", ISSUE_GRIDS.values(), ids=ISSUE_GRIDS)
def test_issue_grids_name_the_dropped_terms_and_are_not_trusted(spec):
    r = _fit(spec, seed=1)
    dropped = r.problem.info.dropped_terms
    names = [d["name"] for d in dropped]
    assert names and set(names) == set(kinematic_candidates("paper")) - set(r.names)
    assert not r.verdict.trusted
    out = r.to_json()
    assert [d["name"] for d in out["dropped_terms"]] == names
    assert all(d["reason"].startswith(d["name"]) for d in out["dropped_terms"])
    assert len(r.verdict.notes) == len(names) and "dropped" in r.verdict.text()
    # the kept terms the truth shows to be biased are the ones the verdict names
    (bias,) = [s for s in r.verdict.reasons if "were dropped" in s]
    off = _off(r, TRUTH)
    assert off and all(f"shift {n}" in bias or f", {n} by" in bias for n in off), (off, bias)


@pytest.mark.parametrize("seed", [2, 3])
@pytest.mark.parametrize("spec", [*ISSUE_GRIDS.values(), "paper"], ids=[*ISSUE_GRIDS, "paper"])
def test_every_term_within_4_sigma_of_the_truth_or_not_trusted(spec, seed):
    _recovered_or_not_trusted(_fit(spec, seed), TRUTH)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4, 12))
@pytest.mark.parametrize(
    "spec", ["-20:20:10,-20:10:15", "-20:20:20,-20:10:10", "-10:10:5,0:0:5", "0:20:5,-20:10:10"]
)
def test_more_partial_grids_recover_or_are_not_trusted(spec, seed):
    r = _fit(spec, seed)
    _recovered_or_not_trusted(r, TRUTH)
    if r.problem.info.dropped_terms:
        assert all(d["reason"] for d in r.to_json()["dropped_terms"])


def test_the_paper_grid_drops_nothing_and_is_trusted():
    free, dropped = default_free_choice(simulate_grid(noise_arcsec=2.0, seed=1))
    assert free == kinematic_candidates("paper") and dropped == ()


def test_a_dropped_term_without_effect_is_a_note_not_a_reason():
    # the 7-pose column at azimuth 0: the platform's azimuth-axis tilts do not act there
    truth = {"ac_zero_az": -820.0, "platform_el_tilt_y": 300.0}
    r = _fit("0:0:5,-20:10:5", seed=1, truth=truth)
    silent = {d["name"] for d in r.problem.info.dropped_terms if not d["absorbed"]}
    assert {"platform_az_tilt_x", "platform_az_tilt_y"} <= silent
    bias = " ".join(s for s in r.verdict.reasons if "were dropped" in s)
    assert not any(f"{n} would shift" in bias for n in silent)
    assert any("platform_az_tilt_x has no effect" in n for n in r.verdict.notes)


@pytest.mark.parametrize("setup_file", ["yaw_pitch", "three_joints"])
def test_a_users_toml_gimbal_names_its_dropped_terms(setup_file, tmp_path, request):
    if setup_file == "yaw_pitch":
        setup = str(request.path.parent / "data" / "yaw_pitch.toml")
    else:
        setup = str(tmp_path / "three.toml")
        (tmp_path / "three.toml").write_text(THREE_JOINTS)
    cands = kinematic_candidates(setup)
    truth = {n: 30.0 * (1 + i % 3) * (-1) ** i for i, n in enumerate(cands)}
    r = _fit("-4:4:1,-4:4:1", seed=1, truth=truth, setup=setup, noise=1.0)
    names = {d["name"] for d in r.problem.info.dropped_terms}
    assert {"yaw_zero", "pitch_zero"} <= names  # = -ac_zero_az, -ac_zero_el on this grid
    assert not r.verdict.trusted and any("were dropped" in s for s in r.verdict.reasons)
    _recovered_or_not_trusted(r, truth)
    if setup_file == "three_joints":  # a roll about the mirror normal moves no readout
        assert "roll_zero" in names and "roll_zero" not in r.names


def test_a_correlation_of_0_9999_is_a_reason_not_a_footnote():
    # terms known to 27 arcsec on a 1-arcsec grid, correlated +0.99998: was TRUSTED
    truth = {"ac_zero_az": -820.0, "platform_az_zero": -180.0}
    grid = simulate_grid(truth_arcsec=truth, noise_arcsec=1.0, seed=1,
                         poses=parse_grid_spec("-20:20:5,-2:2:1"))  # fmt: skip
    r = fit(build_problem(grid, free=list(truth)))
    assert abs(r.correlation[0, 1]) >= CORRELATION_LIMIT and np.all(r.stderr < 60.0)
    assert not r.verdict.trusted
    (reason,) = r.verdict.reasons
    assert "ac_zero_az and platform_az_zero" in reason and "correlated" in reason


def test_the_dropped_term_scale_is_the_default_prior_width():
    from isp_jax.bayes.priors import DEFAULT_TERM_PRIOR

    assert DROPPED_TERM_SCALE_ARCSEC == DEFAULT_TERM_PRIOR.sd


def test_cli_simulate_then_fit_a_column_exits_3_and_reports_the_dropped_terms(tmp_path, capsys):
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps(TRUTH))
    grid = tmp_path / "g.csv"
    argv = ["simulate", "--out", str(grid), "--truth", str(truth), "--noise-arcsec", "2",
            "--seed", "1", "--grid=0:0:5,-20:10:5"]  # fmt: skip
    assert main(argv) == 0
    assert main(["fit", str(grid), "--out", str(tmp_path / "r")]) == 3
    out = capsys.readouterr().out
    assert "verdict: NOT TRUSTED" in out and "dropped from the default free set" in out
    data = json.loads((tmp_path / "r" / "fit.json").read_text())
    names = [d["name"] for d in data["dropped_terms"]]
    assert "platform_el_zero" in names and not data["verdict"]["trusted"]
    report = (tmp_path / "r" / "report.md").read_text()
    assert "## Terms dropped from the default free set" in report
    assert all(f"`{n}`" in report for n in names)
    assert "Terms dropped" in (tmp_path / "r" / "report.html").read_text()
