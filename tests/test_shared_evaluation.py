"""The pointing fit's shortcuts give the same arrays as the plain evaluation, bit for bit.

:class:`isp_jax.runtime.shared_trig.SharedTrig` shares each function of the position among
a model's TPOINT terms, and :func:`isp_jax.kinds.base._numpy_fixed_point` steps only the
poses still moving; both are checked here against the evaluation written out plainly (each
term's basis with numpy, every pose for every step), with ``np.array_equal``.
"""

from __future__ import annotations

import numpy as np
import pytest

from isp_jax.io.angle_text import RAD_PER_UNIT
from isp_jax.io.grid_format import ANGLE_UNITS
from isp_jax.kinds.base import FIXED_POINT_STEPS, _numpy_fixed_point
from isp_jax.models.tpoint.terms import MOUNT_TERMS, corrections, lookup
from isp_jax.runtime.shared_trig import SharedTrig
from isp_jax.units import ARCSEC

RNG = np.random.default_rng(20260406)
AZ = RNG.uniform(0.0, 2 * np.pi, 500)
EL = RNG.uniform(0.1, 1.45, 500)


def _plain_corrections(values, names, x, y, mount, phi):
    """Each term's basis with its own numpy calls, summed in the terms' order."""
    d_x = d_y = np.zeros_like(np.asarray(y, dtype=np.float64))
    for value, name in zip(values, names, strict=True):
        b_x, b_y = lookup(name, mount).basis(x, y, phi)
        d_x, d_y = d_x + value * b_x, d_y + value * b_y
    return d_x, d_y


def test_shared_functions_are_numpys_arrays_computed_once_and_read_only():
    shared = SharedTrig()
    for name in ("sin", "cos", "tan", "zeros_like", "ones_like"):
        first = getattr(shared, name)(AZ)
        assert np.array_equal(first, getattr(np, name)(AZ))
        assert getattr(shared, name)(AZ) is first and not first.flags.writeable
    assert shared.sin(AZ.copy()) is not shared.sin(AZ)  # another array, another value
    assert shared.arctan2 is np.arctan2


@pytest.mark.parametrize("mount", ["altaz", "equat"])
def test_a_models_corrections_are_the_sum_of_its_terms_bases(mount):
    names = tuple(MOUNT_TERMS[mount])
    values = RNG.normal(0.0, 30.0, len(names))
    got = corrections(values, names, AZ, EL, mount=mount, latitude_rad=0.52)
    want = _plain_corrections(values, names, AZ, EL, mount, 0.52)
    assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))


def test_the_moving_poses_fixed_point_is_every_steps_loop():
    names = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
    values = np.array([300.0, -200.0, 40.0, 25.0, 12.0, -8.0, 30.0, 5.0])

    def step(x, y, p):
        d_x, d_y = corrections(values, names, p[0], p[1])
        return np.stack([x + d_x * ARCSEC, y + d_y * ARCSEC])

    want = np.stack([AZ, EL])
    for _ in range(FIXED_POINT_STEPS):
        want = step(AZ, EL, want)
    got = _numpy_fixed_point(step, AZ.reshape(20, 25), EL.reshape(20, 25))
    assert got.shape == (2, 20, 25) and np.array_equal(got.reshape(2, -1), want)


def test_the_grid_readers_units_are_the_angle_texts():
    assert ANGLE_UNITS == tuple(RAD_PER_UNIT)
