"""The one Jacobian of a problem: of the (weighted) whitened residuals.

What every solve minimises is ``sqrt(w)·mask·r/σ`` (:func:`weighted_whitened`,
``r`` the raw residuals observed - model in display units, ``σ`` per residual,
``w`` the robust weights, 1 for an ordinary fit). Its Jacobian with respect to
the free terms (forward mode: few terms, many residuals) is what the
covariance, the identifiability verdict, the default free sets of
:func:`isp_jax.build.default_free`, the posterior's start and the Gauss-Newton
steps all use. :func:`jacobian_fn` is compiled once per residual function;
:func:`traced_jacobian` is the same function for use inside a trace.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.runtime.kept import kept_program

__all__ = ["weighted_whitened", "traced_jacobian", "jacobian_fn", "jacobian", "linearised_fn"]


def weighted_whitened(residual_fn):
    """``(theta, (data, weights)) -> sqrt(w)·mask·r/σ``: what every solve minimises.

    Unmeasured entries are 0 through a ``where`` (not a product), so a
    non-finite model value there cannot leak in.
    """

    def fn(theta, args):
        data, weights = args
        raw = jnp.where(data["mask"] > 0, residual_fn(theta, data), 0.0)
        return jnp.sqrt(weights) * raw / data["sigma"]

    return fn


def traced_jacobian(residual_fn):
    """Traceable ``(theta, data, weights) -> d(weighted whitened)/d theta`` (not jitted)."""
    fn = weighted_whitened(residual_fn)
    return lambda theta, data, weights: jax.jacfwd(fn)(theta, (data, weights))


@kept_program("jacobian", maxsize=256)  # as many as the residual functions kept
def jacobian_fn(residual_fn):
    """Jitted :func:`traced_jacobian` of ``residual_fn``, made once per function; called
    with concrete arrays. A kept program where programs are kept
    (:func:`isp_jax.runtime.kept.kept_program`: traced once per machine, same numbers)."""
    return traced_jacobian(residual_fn)


@bounded_cache(256)  # as many as the residual functions kept
def linearised_fn(residual_fn):
    """Jitted ``(theta, data, weights) -> (weighted whitened, its Jacobian)`` of
    ``residual_fn``, made once per function: everything a linear model's fit needs
    (:mod:`isp_jax.fitting.single`), in one program.

    Not a kept (exported) program: calling an exported program on the CPU initialises
    JAX's LAPACK, which imports scipy.linalg, and this program has no LAPACK call; its
    trace is short and JAX's persistent cache keeps its compilation."""
    fn = weighted_whitened(residual_fn)

    def linearised(theta, data, weights):
        return fn(theta, (data, weights)), jax.jacfwd(fn)(theta, (data, weights))

    return small_program_jit(linearised)


def jacobian(problem, theta, *, sigma=None, weights=None) -> np.ndarray:
    """The whitened Jacobian ``(n_residuals, n_free)`` of ``problem`` at ``theta`` (numpy).

    ``sigma`` replaces the problem's per-residual σ (e.g. a sampled noise
    level, or the σ of a planned measurement); ``weights`` are robust weights
    (default 1). The shapes are the problem's, so the compiled program is shared.
    """
    with jax.enable_x64(True):  # numpy in: no eager programs to compile (fitting.single)
        data = dict(problem.data)
        shape = np.shape(data["mask"])
        if sigma is not None:
            data["sigma"] = np.broadcast_to(np.asarray(sigma, np.float64), shape)
        w = np.ones(shape, dtype=np.float64) if weights is None else weights
        theta = np.asarray(theta, dtype=np.float64)
        jac = jacobian_fn(problem.residual_fn)(theta, data, np.asarray(w, dtype=np.float64))
    return np.asarray(jac, dtype=np.float64)
