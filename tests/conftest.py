"""Test configuration: float64 on, warnings are errors (pyproject), seeded keys."""

import jax
import numpy as np
import pytest

import isp_jax  # noqa: F401  (turns float64 on)

jax.config.update("jax_enable_x64", True)

BATCH_SHAPES = [(), (1,), (5,), (3, 1, 2)]


@pytest.fixture
def rng():
    return np.random.default_rng(20161771)


@pytest.fixture
def key():
    return jax.random.key(20161771)
