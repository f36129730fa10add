"""The exact chain and the fits across batch shapes, as the algebra is tested.

The chain broadcasts commands and errors over any batch shape; the batched fit solves a
stack of grids. Both must give, member by member, what the unbatched call gives.
"""

import numpy as np
import pytest
from helpers import BATCH_SHAPES, KINEMATIC_TRUTH, simulated_grid

import isp_jax as ij
from isp_jax.models.chain import readout
from isp_jax.models.setups import load_setup
from isp_jax.units import ARCSEC


@pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
@pytest.mark.parametrize("setup", ["paper", "altaz"])
def test_readout_broadcasts_over_batch_shapes(rng, shape, setup):
    s = load_setup(setup)
    first = rng.uniform(-0.5, 0.5, shape)
    second = rng.uniform(-0.3, 0.3, shape)
    commands = s.pose_commands(first, second)
    errors = {n: rng.normal(0.0, 50.0, shape) * ARCSEC for n in ij.error_names(s)[:3]}
    az, el = readout(s, errors, commands)
    assert az.shape == el.shape == shape
    flat = {k: np.ravel(v) for k, v in commands.items()}
    flat_err = {k: np.ravel(v) for k, v in errors.items()}
    for i in range(max(1, int(np.prod(shape)))):
        one = readout(s, {k: v[i] for k, v in flat_err.items()}, {k: v[i] for k, v in flat.items()})
        np.testing.assert_allclose(np.ravel(az)[i], one[0], rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.ravel(el)[i], one[1], rtol=0, atol=1e-15)


def test_batched_fit_equals_single_fits_member_by_member():
    # 35 grids of the same poses, only the readouts stacked: the shape of
    # test_fitting_batch's kinematic_batch, so the suite compiles this batch program once
    # (a batch of fewer than 8 grids is padded to 8 and would compile another)
    grids = [simulated_grid(noise_arcsec=1.0, seed=s) for s in range(35)]
    problems = [ij.build_problem(g, free=tuple(KINEMATIC_TRUTH)) for g in grids]
    channels = ("readout_az", "readout_el")
    stack = dict(problems[0].data) | {c: np.stack([p.data[c] for p in problems]) for c in channels}
    batch = ij.fit_batch(problems[0], stack)
    assert np.shape(batch.value) == (len(grids), len(KINEMATIC_TRUTH))
    for i, p in enumerate(problems):
        single = ij.fit(p)
        np.testing.assert_allclose(batch.value[i], single.value, atol=1e-6 * single.stderr.min())
        np.testing.assert_allclose(batch.stderr[i], single.stderr, rtol=1e-6)
