"""fit_batch: the same fit vmapped over a stack of grids, per-grid results and status."""

import dataclasses

import numpy as np
import pytest
from helpers import KINEMATIC_TRUTH, PAPER_TRUTH, paper_model_grid, simulated_grid

from isp_jax.build import build_problem
from isp_jax.data import paper_poses
from isp_jax.errors import InputError
from isp_jax.fitting import fit, fit_batch
from isp_jax.fitting.registry import SOLVERS
from isp_jax.models.chain import readout
from isp_jax.units import ARCSEC

TRUTH = PAPER_TRUTH
N_GRIDS, CHUNK, NOISE = 1000, 250, 3.0


def paper_stack(rng, n):
    grid = dataclasses.replace(paper_model_grid(), readout_el=None, source="stack")
    clean = grid.readout_az
    problem = build_problem(grid, model="paper", sigma_arcsec=NOISE)
    stack = dict(problem.data)
    stack["readout_az"] = clean + rng.normal(0.0, NOISE * ARCSEC, (n, 63))
    stack["mask"] = np.ones((n, 63))  # per grid, so the tests below share one compiled call
    return problem, stack


@pytest.fixture(scope="module")
def kinematic_batch():
    """35 simulated grids of the example's poses, truths ~ N(0, 300") on the default free set."""
    rng = np.random.default_rng(5)
    grid = simulated_grid()
    problem = build_problem(grid)
    truth = rng.normal(0.0, 300.0, (35, problem.n_params))
    errors = {n: truth[:, i : i + 1] * ARCSEC for i, n in enumerate(problem.names)}
    commands = {k: np.asarray(v)[None, :] for k, v in problem.data["commands"].items()}
    az, el = (np.asarray(x) for x in readout("paper", errors, commands))
    noise = rng.normal(0.0, 2.0 * ARCSEC, (2, *az.shape))
    stack = dict(problem.data) | {"readout_az": az + noise[0], "readout_el": el + noise[1]}
    return problem, stack, fit_batch(problem, stack)


@pytest.fixture(scope="module")
def batch():
    problem, stack = paper_stack(np.random.default_rng(7), N_GRIDS)
    return problem, stack, fit_batch(problem, stack, chunk_size=CHUNK)


def test_recovery_of_simulated_truth_within_the_stated_standard_errors(batch):
    """Over 1,000 seeds the normalised errors (value - truth)/stderr have mean 0 and spread 1."""
    _, _, result = batch
    assert len(result) == N_GRIDS and result.converged.all() and result.identifiable.all()
    z = result.normalised_errors([TRUTH[n] for n in result.names])
    assert np.all(np.abs(z.mean(axis=0)) < 0.12)
    assert np.all(np.abs(z.std(axis=0) - 1.0) < 0.08)
    assert np.mean(np.abs(z) < 1.96) == pytest.approx(0.95, abs=0.025)
    assert result.messages[0] == "converged"


def test_default_chord_members_agree_with_single_fits_to_1e_6_sigma(batch):
    """The default batch solver (verified chord) lands on each grid's single-fit optimum."""
    problem, stack, result = batch
    assert result.solver == "chord" and not result.refitted.any()
    for i in (0, 1, N_GRIDS - 1):
        data = dict(stack, readout_az=stack["readout_az"][i], mask=stack["mask"][i])
        one = fit(problem.with_data(data))
        assert np.max(np.abs(result.value[i] - one.value) / one.stderr) < 1e-6
        np.testing.assert_allclose(result.stderr[i], one.stderr, rtol=1e-6)
        assert result.cost[i] == pytest.approx(one.cost, rel=1e-9)


def test_kinematic_chord_members_agree_with_single_fits(kinematic_batch):
    """Kinematic model, 8 free terms, truths of 300": chord vs single fits, 1e-6 sigma."""
    problem, stack, result = kinematic_batch
    assert result.converged.all() and not result.refitted.any()
    for i in range(0, len(result), 7):
        data = stack | {c: stack[c][i] for c in ("readout_az", "readout_el")}
        one = fit(problem.with_data(data))
        assert np.max(np.abs(result.value[i] - one.value) / one.stderr) < 1e-6
        np.testing.assert_allclose(result.stderr[i], one.stderr, rtol=1e-6)


# every registered optimistix solver, vmapped; LM (the default) in the fast suite
@pytest.mark.parametrize(
    "solver", [pytest.param(s, marks=() if s == "lm" else pytest.mark.slow) for s in SOLVERS]
)
def test_optimistix_batch_members_equal_single_fits(batch, solver):
    problem, stack, _ = batch
    part = dict(stack, readout_az=stack["readout_az"][:CHUNK], mask=stack["mask"][:CHUNK])
    result = fit_batch(problem, part, solver=solver, chunk_size=CHUNK)
    for i in (0, 1, CHUNK - 1):
        data = dict(stack, readout_az=stack["readout_az"][i], mask=stack["mask"][i])
        one = fit(problem.with_data(data), solver=solver)
        np.testing.assert_allclose(result.value[i], one.value, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(result.stderr[i], one.stderr, rtol=1e-6)
        # Not the iteration count: the batched and the single program are separate
        # compilations, and where LM's last steps sit at its stopping tolerance they may
        # stop several steps apart (21 vs 28 on an AMD EPYC) at the same optimum.
        assert result.cost[i] == pytest.approx(one.cost, rel=1e-9)


def test_grids_the_chord_cannot_verify_are_refitted_by_optimistix(kinematic_batch):
    """Starts far from the optimum (30 degrees): the chord's fixed steps cannot verify
    convergence there; those grids, and only those, are re-solved by LM, and say so."""
    problem, stack, result = kinematic_batch
    starts = np.zeros((len(result), problem.n_params))
    starts[:3] = 30.0 * 3600.0
    again = fit_batch(problem, stack, theta0=starts)
    assert again.refitted[:3].all() and not again.refitted[3:].any()
    assert again.converged.all()
    # each run is within 1e-6 sigma of the optimum (the chunk's shared J0 differs)
    assert np.max(np.abs(again.value - result.value) / result.stderr) < 2e-6


def test_chord_verifies_only_grids_it_has_brought_to_the_optimum(kinematic_batch):
    """100" noise: Gauss-Newton contracts slowly, and a last step with the previous
    Jacobian looks small short of the optimum (before: 26 of these 35 grids passed, up to 3e-4
    sigma away). Every grid the chord verifies is within 1e-6 sigma of its single fit;
    the others are refitted by LM and agree too."""
    problem, stack, _ = kinematic_batch
    rng = np.random.default_rng(12)
    noisy = stack | {c: stack[c] + rng.normal(0.0, 100.0 * ARCSEC, stack[c].shape)
                     for c in ("readout_az", "readout_el")}  # fmt: skip
    result = fit_batch(problem, noisy)
    assert result.refitted.any() and result.converged.all()
    for i in range(len(result)):
        one = fit(problem.with_data(noisy | {c: noisy[c][i] for c in ("readout_az", "readout_el")}))
        assert np.max(np.abs(result.value[i] - one.value) / one.stderr) < 1e-6


def test_padded_last_chunk_and_fixed_gauss_newton(batch):
    problem, stack, result = batch
    n = CHUNK + 10  # the second chunk is padded to CHUNK by repeating its last grid
    part = dict(stack, readout_az=stack["readout_az"][:n], mask=stack["mask"][:n])
    again = fit_batch(problem, part, chunk_size=CHUNK)
    np.testing.assert_array_equal(again.value, result.value[:n])
    steps = 4  # a fixed-step solver takes the steps it is given: its contract, not a count
    fast = fit_batch(
        problem, part, solver="gauss_newton_fixed", fixed_steps=steps, chunk_size=CHUNK
    )
    assert fast.converged.all() and (fast.iterations == steps).all()
    np.testing.assert_allclose(fast.value, result.value[:n], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(fast.stderr, result.stderr[:n], rtol=1e-6)


def test_per_grid_status_and_identifiability(batch):
    problem, stack, _ = batch
    level = np.isclose(paper_poses()[1], 0.0)  # E = 0: tan E = 0, sec E = 1
    readouts, masks = stack["readout_az"][:CHUNK].copy(), stack["mask"][:CHUNK].copy()
    masks[3] = level  # grid 3 measured only at E = 0: not identifiable
    readouts[5, 10] = np.nan  # grid 5 has a NaN readout marked as measured: no finite cost
    result = fit_batch(problem, dict(stack, readout_az=readouts, mask=masks), chunk_size=CHUNK)
    others = ~np.isin(np.arange(CHUNK), [3, 5])
    assert not result.identifiable[3] and np.isnan(result.stderr[3]).all()
    assert not result.converged[5]
    assert result.messages[3] == "converged" and len(result.messages) == CHUNK
    assert result.identifiable[others].all() and result.converged[others].all()
    assert np.isfinite(result.stderr[others]).all()


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda s: s | {"readout_az": s["readout_az"][:, :10]}, "does not match"),
        (lambda s: s | {"sigma": np.ones((3, 63))}, "common leading"),
        (lambda s: s | {"sigma": np.ones((3, 7))}, "does not match"),
        (lambda s: {"readout_az": s["readout_az"]}, "structure"),
    ],
)
def test_bad_stacks_raise_input_error(batch, change, match):
    problem, stack, _ = batch
    with pytest.raises(InputError, match=match):
        fit_batch(problem, change(dict(stack)))


def test_bad_options_raise_input_error(batch):
    problem, stack, _ = batch
    with pytest.raises(InputError, match="solver"):
        fit_batch(problem, stack, solver="newton")
    with pytest.raises(InputError, match="chunk_size"):
        fit_batch(problem, stack, chunk_size=0)
    with pytest.raises(InputError, match="theta0"):
        fit_batch(problem, stack, theta0=np.zeros(2))


@pytest.mark.slow
def test_kinematic_recovery_over_many_seeds():
    """The default kinematic free set, 300 noisy simulated grids: normalised errors ~ N(0, 1)."""
    rng = np.random.default_rng(11)
    grid = simulated_grid()
    problem = build_problem(grid)
    stack = dict(problem.data)
    for c in ("az", "el"):
        clean = getattr(grid, f"readout_{c}")
        stack[f"readout_{c}"] = clean + rng.normal(0.0, ARCSEC, (300, 63))
    result = fit_batch(problem, stack, solver="gauss_newton_fixed", chunk_size=300)
    assert result.converged.all()
    z = result.normalised_errors([KINEMATIC_TRUTH[n] for n in result.names])
    assert np.all(np.abs(z.mean(axis=0)) < 0.2)
    assert np.all(np.abs(z.std(axis=0) - 1.0) < 0.12)
