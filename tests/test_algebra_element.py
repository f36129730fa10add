"""Element, the base of Quaternion and Octonion: immutable, picklable, a one-leaf pytree."""

from __future__ import annotations

import pickle
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax import Octonion, Quaternion


@pytest.mark.parametrize(("cls", "n"), [(Quaternion, 4), (Octonion, 8)])
def test_one_array_leaf_through_jit_vmap_grad_and_pickle(cls, n):
    x = cls(jnp.arange(2.0 * n).reshape(2, n) + 1.0)
    field = cls.__slots__[0]
    leaves, tree = jax.tree.flatten(x)
    assert len(leaves) == 1 and leaves[0] is getattr(x, field)
    assert type(jax.tree.unflatten(tree, leaves)) is cls
    doubled = jax.jit(lambda y: jax.tree.map(lambda a: 2 * a, y))(x)
    assert type(doubled) is cls and np.array_equal(getattr(doubled, field), 2 * getattr(x, field))
    norms = jax.vmap(lambda y: jnp.sum(getattr(y, field) ** 2))(x)
    assert norms.shape == (2,)
    grad = jax.grad(lambda y: jnp.sum(getattr(y, field) ** 2))(x)
    assert np.allclose(getattr(grad, field), 2 * getattr(x, field))
    back = pickle.loads(pickle.dumps(x))
    assert type(back) is cls and np.array_equal(getattr(back, field), getattr(x, field))
    assert repr(x).startswith(f"{cls.__name__}({field}=")


@pytest.mark.parametrize("cls", [Quaternion, Octonion])
def test_immutable(cls):
    x = cls(jnp.zeros(4 if cls is Quaternion else 8).at[0].set(1.0))
    with pytest.raises(AttributeError, match="immutable"):
        setattr(x, cls.__slots__[0], jnp.ones(4))
    with pytest.raises(AttributeError, match="immutable"):
        x.other = 1
    with pytest.raises(ValueError, match="shape"):
        cls(jnp.ones(3))


def test_the_algebra_does_not_import_equinox():
    code = (
        "import sys, isp_jax\nisp_jax.Quaternion([1.0, 0, 0, 0])\nprint('equinox' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
