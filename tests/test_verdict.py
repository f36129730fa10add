"""The plausibility verdict: a result is trusted only when the data determine it.

Recovery of simulated truth within the stated standard errors, and nonsense
inputs (random readouts, degrees in an arcsec column, swapped columns, a
stated sigma far too small, a free set that cannot be separated) flagged with
a reason that names the cause.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from isp_jax.build import build_problem
from isp_jax.cli import main
from isp_jax.data import example_grid_path, example_truth_path, read_grid
from isp_jax.errors import InputError
from isp_jax.fitting.single import fit
from isp_jax.fitting.verdict import (
    PLAUSIBLE_LIMIT_ARCSEC,
    SMALL_ANGLE_LIMIT_ARCSEC,
    plausibility,
)
from isp_jax.information.identifiability import DETERMINED_SCALE_ARCSEC, determined
from isp_jax.simulate import simulate_grid
from isp_jax.units import ARCSEC_PER_DEG

DEFAULT_TERM_PRIOR_SD_ARCSEC = 600.0  # isp_jax.bayes.priors (test_partial_grids checks)
TRUTH = json.loads(example_truth_path().read_text())["truth_arcsec"]


@pytest.fixture(scope="module")
def example_fit():
    return fit(build_problem(read_grid(example_grid_path())))


def _fit_grid(grid, **options):
    return fit(build_problem(grid, **{k: v for k, v in options.items() if k != "require"}),
               require_arcsec=options.get("require"))  # fmt: skip


def _simulated(noise=2.0, truth=None, seed=3):
    return simulate_grid(setup="paper", truth_arcsec=TRUTH if truth is None else truth,
                         noise_arcsec=noise, seed=seed)  # fmt: skip


def test_default_example_recovers_every_term_within_its_standard_error(example_fit):
    r = example_fit
    assert r.converged and r.verdict.trusted, r.verdict.reasons
    for name, value, err in zip(r.names, r.value, r.stderr, strict=True):
        assert abs(value - TRUTH[name]) < err, name
        assert err < 0.35 * abs(TRUTH[name]), name  # well below the term
    assert set(r.names) == set(TRUTH)


def test_fit_json_carries_the_verdict_contract(example_fit):
    out = example_fit.to_json()
    assert out["verdict"] == {"trusted": True, "reasons": []}
    det = out["identifiability"]["determined"]
    assert det["scale_arcsec"] == DETERMINED_SCALE_ARCSEC and det["all_determined"]


def test_table2_imitation_is_not_trusted_and_says_why():
    r = fit(build_problem(read_grid(example_grid_path("paper_table2"))))
    assert not r.verdict.trusted
    text = " ".join(r.verdict.reasons)
    assert "not determined" in text and "small-angle" in text


def test_ideal_platform_with_terms_near_zero_is_trusted():
    r = _fit_grid(_simulated(noise=1.5, truth={}))
    assert r.verdict.trusted, r.verdict.reasons
    assert np.all(np.abs(r.value) < 4 * r.stderr)


def test_pure_random_readouts_are_flagged():
    g = _simulated()
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 3000.0, size=(2, g.n_poses)) / 206264.80624709636
    r = _fit_grid(replace(g, readout_az=noise[0], readout_el=noise[1]))
    assert not r.verdict.trusted
    assert any("explains little" in s or "small-angle" in s for s in r.verdict.reasons)


def test_degrees_in_an_arcsec_column_get_a_units_hint():
    g = _simulated()
    r = _fit_grid(replace(g, readout_az=g.readout_az / 3600, readout_el=g.readout_el / 3600))
    assert not r.verdict.trusted
    assert "degrees" in " ".join(r.verdict.reasons) and "3600" in " ".join(r.verdict.reasons)


def test_swapped_readout_columns_are_flagged():
    g = _simulated()
    r = _fit_grid(replace(g, readout_az=g.readout_el, readout_el=g.readout_az))
    assert not r.verdict.trusted


def test_scatter_far_above_a_stated_sigma_is_flagged():
    r = _fit_grid(_simulated(noise=2.0), sigma_arcsec=0.2)
    assert any("stated --sigma-arcsec" in s for s in r.verdict.reasons)
    r = _fit_grid(_simulated(noise=2.0), sigma_arcsec=2.0)
    assert r.verdict.trusted, r.verdict.reasons


def test_not_identifiable_free_set_is_not_trusted():
    free = ["ac_zero_az", "turntable_az_zero", "platform_el_tilt_y"]
    r = _fit_grid(_simulated(), free=free)
    assert not r.identifiability.identifiable
    assert not r.verdict.trusted and "NOT identifiable" in r.verdict.reasons[0]


def test_require_arcsec_is_the_stated_scale():
    g = _simulated()
    strict = _fit_grid(g, require=0.5)
    assert not strict.verdict.trusted
    assert "--require-arcsec" in strict.verdict.reasons[0]
    assert _fit_grid(g, require=100.0).verdict.trusted


def test_determined_rule_units_and_missing_errors():
    d = determined(("a", "b", "c"), ("arcsec", "arcsec", "ppm"), np.array([1.0, 70.0, 1e9]))
    assert d.undetermined == {"b": 70.0} and d.judged == ("a", "b")
    assert set(determined(("a",), ("arcsec",), None).undetermined) == {"a"}
    with pytest.raises(InputError):
        determined(("a",), ("arcsec",), None, require_arcsec=-1.0)


def test_small_angle_limit_is_one_degree():
    assert SMALL_ANGLE_LIMIT_ARCSEC == ARCSEC_PER_DEG


def test_verdict_function_matches_the_property(example_fit):
    assert plausibility(example_fit) == example_fit.verdict


def test_cli_exit_3_and_the_verdict_for_an_untrusted_result(tmp_path, capsys):
    path = example_grid_path("paper_table2")
    assert main(["fit", str(path), "--out", str(tmp_path / "r")]) == 3
    captured = capsys.readouterr()
    assert "verdict: NOT TRUSTED" in captured.out
    assert "not trusted" in captured.err and captured.err.count("\n") == 1
    data = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert data["verdict"]["trusted"] is False
    report = (tmp_path / "r" / "report.md").read_text()
    assert report.index("## Verdict") < report.index("## Input")
    assert "NOT TRUSTED" in report


def test_the_paper_grid_drops_no_term_and_says_none(example_fit):
    out = example_fit.to_json()
    assert out["dropped_terms"] == [] and example_fit.verdict.notes == ()
    assert "dropped" not in example_fit.verdict.text()


@pytest.mark.parametrize("column", ["readout_az", "turntable_az"])
def test_a_constant_offset_just_under_one_degree_is_not_trusted(column):
    """Issue 21: 0.99° added to a readout (the autocollimator zero) or to the turntable's
    azimuth command (its zero, held at 0 as the reference, = -ac_zero_az exactly) was
    absorbed by ac_zero_az, inside the 1° domain, and TRUSTED."""
    g = _simulated(truth={})
    offset = 0.99 / 180 * np.pi
    if column == "readout_az":
        g = replace(g, readout_az=g.readout_az + offset)
    else:
        g = replace(g, commands=g.commands | {column: g.commands[column] + offset})
    r = _fit_grid(g)
    value = dict(zip(r.names, r.value, strict=True))["ac_zero_az"]
    assert PLAUSIBLE_LIMIT_ARCSEC < abs(value) <= SMALL_ANGLE_LIMIT_ARCSEC
    assert not r.verdict.trusted
    (reason,) = r.verdict.reasons
    assert "implausibly large" in reason and "ac_zero_az" in reason


def test_terms_below_the_plausible_limit_stay_trusted():
    truth = TRUTH | {"ac_zero_az": -0.95 * PLAUSIBLE_LIMIT_ARCSEC}
    r = _fit_grid(_simulated(truth=truth))
    assert r.verdict.trusted, r.verdict.reasons
    assert PLAUSIBLE_LIMIT_ARCSEC == 3 * DEFAULT_TERM_PRIOR_SD_ARCSEC


def test_a_drift_rate_is_judged_per_unit_of_its_covariate():
    # IA:time ± 500 arcsec/hour is not determined; a rate in a unit that is not arcsec per
    # something is not judged; the text names each term's unit and counts the judged terms
    d = determined(("IA", "IA:time", "k"), ("arcsec", "arcsec/hour", "ppm"),
                   np.array([1.0, 500.0, 1e9]))  # fmt: skip
    assert set(d.undetermined) == {"IA:time"} and d.judged == ("IA", "IA:time")
    assert "1 of 2 free terms" in d.text() and "IA:time ± 500 arcsec/hour" in d.text()
    assert determined(("IA:time",), ("arcsec/hour",), np.array([0.5])).all_determined
