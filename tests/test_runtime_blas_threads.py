"""single_blas_thread: one OpenBLAS thread inside the block, each library's count put back."""

import numpy as np
import pytest

from isp_jax.runtime.blas_threads import _controls, single_blas_thread


def _counts():
    return [get() for _, get in _controls()]


def test_one_thread_inside_and_counts_restored_after_an_error():
    if not _controls():
        pytest.skip("no OpenBLAS entry point found in numpy's or scipy's wheel")
    before = _counts()
    with pytest.raises(ValueError), single_blas_thread():
        assert _counts() == [1] * len(before)
        raise ValueError("inside")
    assert _counts() == before


def test_eigendecomposition_inside_matches_outside():
    a = np.random.default_rng(3).normal(size=(60, 300))
    m = a @ a.T
    outside = np.linalg.eigvalsh(m)
    with single_blas_thread():
        w, u = np.linalg.eigh(m)
    np.testing.assert_allclose(w, outside, rtol=1e-12)
    np.testing.assert_allclose((u * w) @ u.T, m, rtol=0, atol=1e-9 * np.abs(m).max())
