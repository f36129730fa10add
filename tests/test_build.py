"""build_problem: residuals, masks, sigma, free/fixed terms and the default free sets."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import DEFAULT_PAPER_SETUP, simulated_grid
from helpers import KINEMATIC_TRUTH as TRUTH

from isp_jax.build import ARCSEC, build_problem, default_free, kinematic_candidates
from isp_jax.data import Grid
from isp_jax.errors import InputError
from isp_jax.kinds.catalog import term_names


@pytest.fixture(scope="module")
def grid():
    return simulated_grid(TRUTH)


@pytest.fixture(scope="module")
def problem(grid):
    return build_problem(grid)


def test_default_kinematic_free_set_on_the_paper_grid(problem):
    assert kinematic_candidates("paper") == DEFAULT_PAPER_SETUP
    assert problem.names == DEFAULT_PAPER_SETUP
    assert problem.model == "kinematic" and problem.info.default_free
    assert problem.units == ("arcsec",) * 8
    # every other catalog term is held, at 0
    others = set(term_names("kinematic", "paper")) - set(DEFAULT_PAPER_SETUP)
    assert problem.fixed == dict.fromkeys(sorted(others), 0.0) and len(others) == 11


def test_residuals_vanish_at_the_truth_and_order_channels_az_then_el(problem):
    theta = jnp.asarray([TRUTH[n] for n in problem.names])
    np.testing.assert_allclose(problem.residuals(theta), 0.0, atol=1e-7)
    assert list(problem.channels) == ["az"] * 63 + ["el"] * 63
    at_zero = np.asarray(problem.residuals(jnp.zeros(8)))
    assert np.max(np.abs(at_zero)) > 10.0  # the terms are seen in the readouts
    np.testing.assert_array_equal(problem.info.pose_index, np.tile(np.arange(63), 2))


@pytest.mark.slow
def test_default_free_set_with_the_azimuth_channel_only():
    grid = simulated_grid(TRUTH, el=False)
    got = default_free(grid)
    assert got == tuple(
        n for n in DEFAULT_PAPER_SETUP if n not in ("ac_zero_el", "platform_el_tilt_z")
    )


def test_mask_from_nans_and_sigma_per_channel(grid):
    az = grid.readout_az.copy()
    az[[3, 7]] = np.nan
    holey = Grid(grid.commands, az, grid.readout_el)
    p = build_problem(holey, free=DEFAULT_PAPER_SETUP, sigma_arcsec={"az": 2.0, "el": 0.5})
    assert p.n_used == 124
    assert np.asarray(p.mask)[[3, 7]].tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(p.sigma, np.r_[np.full(63, 2.0), np.full(63, 0.5)])
    assert np.all(np.isfinite(np.asarray(p.residuals(jnp.zeros(8)))))
    assert build_problem(grid, free=DEFAULT_PAPER_SETUP, sigma_arcsec=3.0).sigma[0] == 3.0


def test_fixed_terms_enter_the_model(grid):
    free = DEFAULT_PAPER_SETUP[:7]
    held = {"platform_az_tilt_y": TRUTH["platform_az_tilt_y"]}
    p = build_problem(grid, free=free, fixed=held)
    assert p.fixed["platform_az_tilt_y"] == -8.0 and p.fixed["mount_x"] == 0.0
    theta = jnp.asarray([TRUTH[n] for n in free])
    np.testing.assert_allclose(p.residuals(theta), 0.0, atol=1e-7)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"free": ["platform_wobble"]}, "unknown terms.*valid: turntable_az_zero"),
        ({"free": "ac_zero_az,ac_zero_az"}, "more than once"),
        ({"free": ["ac_zero_az"], "fixed": {"ac_zero_az": 1.0}}, "both free and fixed"),
        ({"free": ["ac_zero_az"], "fixed": {"nope": 1.0}}, "fixed: unknown terms"),
        ({"free": ["ac_zero_az"], "fixed": {"mount_x": "big"}}, "not a number"),
        ({"free": ["ac_zero_az"], "sigma_arcsec": -1.0}, "positive"),
        ({"free": ["ac_zero_az"], "sigma_arcsec": {"x": 1.0}}, "unknown channels"),
        ({"free": ["ac_zero_az"], "model": "spline"}, "model="),
        ({"free": ["ac_zero_az"], "setup": "hexapod"}, "unknown setup 'hexapod'"),
        ({"free": ["az_zero"], "setup": "altaz"}, "commands.*are not those of setup 'altaz'"),
    ],
)
def test_bad_arguments_raise_input_error(grid, kwargs, match):
    with pytest.raises(InputError, match=match):
        build_problem(grid, **kwargs)


def test_fewer_readouts_than_free_terms_is_an_input_error(grid):
    n = 3
    first = {k: v[:n] for k, v in grid.commands.items()}
    tiny = Grid(first, grid.readout_az[:n], None, source="tiny.csv")
    with pytest.raises(InputError, match="tiny.csv.*3 usable readouts for 8 free terms"):
        build_problem(tiny, free=DEFAULT_PAPER_SETUP)


def test_paper_model_channels(grid):
    p = build_problem(grid, model="paper")
    assert p.names == ("az_zero", "az_nonorth", "az_collim")
    assert set(p.channels) == {"az"} and p.fixed == {"el_zero": 0.0}
    p_el = build_problem(grid, model="paper", free=["az_zero", "el_zero"])
    assert list(p_el.channels) == ["az"] * 63 + ["el"] * 63
    el_only = Grid(grid.commands, None, grid.readout_el)
    assert build_problem(el_only, model="paper").names == ("el_zero",)
    with pytest.raises(InputError, match="no readout_az"):
        build_problem(el_only, model="paper", free=["az_zero"])


def test_paper_model_residual_is_readout_minus_signed_eta(grid):
    from isp_jax.models.eta import eta

    p = build_problem(grid, model="paper")
    expect = (
        grid.readout_az
        + np.asarray(eta(grid.commands["turntable_az"], grid.commands["turntable_el"]))
    ) / ARCSEC
    np.testing.assert_allclose(p.residuals(jnp.zeros(3)), expect, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(p.info.readout_arcsec - p.info.eta_arcsec, expect, atol=1e-9)


def test_pointing_runs_dispatch_to_the_pointing_problems():
    from isp_jax.io import PointingRun

    el = np.deg2rad(np.linspace(20, 80, 12))
    az = np.deg2rad(np.linspace(0, 330, 12))
    run = PointingRun(obs_az=az, obs_el=el, raw_az=az, raw_el=el, masked=np.zeros(12, bool))
    p = build_problem(run, model="tpoint", free=["IA", "IE"])
    assert p.model == "tpoint" and p.names == ("IA", "IE")
    held = build_problem(run, model="tpoint", free=["IE"], fixed={"IA": 1.0})  # issue 22
    assert held.names == ("IE",) and held.fixed == {"IA": 1.0}
    with pytest.raises(InputError, match="fixed"):
        build_problem(run, model="kinematic", fixed={"IA": 1.0})
    with pytest.raises(InputError, match="pointing run"):
        build_problem(run, model="paper")


def test_source_of_the_wrong_type():
    with pytest.raises(InputError, match="Grid or a PointingRun"):
        build_problem({"az": [1.0]})
