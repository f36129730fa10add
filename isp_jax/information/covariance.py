"""The one uncertainty rule: covariance, standard errors and correlation of the free terms.

Used by :func:`isp_jax.fitting.fit`, :func:`isp_jax.fitting.fit_batch`, the
posterior's start (:mod:`isp_jax.bayes.start`) and any design of poses, so that
all of them agree on which free sets are identifiable and on their errors.

Rule. ``J`` is the Jacobian of the whitened residuals at the solution
(:mod:`isp_jax.information.jacobian`), ``n_j`` the norm of its column ``j`` and
``J_s = J N⁻¹`` (``N = diag(n)``) with singular value decomposition
``J_s = U S Vᵀ``. The free set is identifiable when no column is zero and
``s_min / s_max > RANK_RTOL = 1e-6`` (the rank rule of
:mod:`isp_jax.information.identifiability`). Then

    C = s² (JᵀJ)⁻¹ = s² N⁻¹ V S⁻² Vᵀ N⁻¹,   stderr = sqrt(diag C),
    correlation = C_ij / (stderr_i stderr_j),

computed from the scaled columns (the terms' sensitivities differ by orders
of magnitude). ``s²`` is the residual variance ``χ²/dof`` of a fit (so with
the default σ = 1 arcsec the errors are right whatever the true noise level,
on the assumption that the model is right and the noise white), or 1 for the
covariance predicted from a known σ (:func:`predicted_covariance`: the
posterior's start with its noise model, the design of a measurement). When the
rule fails nothing is reported (``None``; NaN in the traced batch entry), and
:attr:`Uncertainty.stderr_or_inf` is ``inf`` for each term of a non-separable
combination (the others keep the error of the determined directions,
``V_r S_r⁻² V_rᵀ`` over the singular values that pass the rule).

:func:`uncertainty` is the numpy entry; :func:`traced_uncertainty` is the same
formula, with the same constants, in ``jax.numpy`` for use inside ``jit`` and
``vmap`` (the batch fit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.information.identifiability import DEFAULT_RTOL, Identifiability, analyse

__all__ = [
    "RANK_RTOL",
    "Uncertainty",
    "uncertainty",
    "predicted_covariance",
    "residual_variance",
    "traced_uncertainty",
    "traced_residual_variance",
    "propagate",
    "mapped_stderr",
    "traced_propagate",
]

#: relative singular value of the column-scaled Jacobian below which a free set is not identifiable
RANK_RTOL = DEFAULT_RTOL


@dataclass(frozen=True)
class Uncertainty:
    """The rule's outcome for one Jacobian (see the module docstring).

    Attributes:
        covariance, stderr, correlation: ``C``, ``sqrt(diag C)``, the correlation;
            ``None`` unless identifiable and ``s²`` is known.
        identifiability: the verdict and the named non-separable combinations.
        stderr_or_inf: ``(n_free,)``: ``stderr`` where identifiable, else ``inf`` for
            each term of a non-separable combination (all ``inf`` without ``s²``).
        s2: the residual variance used (1 for a predicted covariance), or ``None``.
    """

    covariance: np.ndarray | None
    stderr: np.ndarray | None
    correlation: np.ndarray | None
    identifiability: Identifiability
    stderr_or_inf: np.ndarray
    s2: float | None


def _scaled_inverse(jac, xp):
    """``(V_r S_r⁻² V_rᵀ / (n nᵀ), s, n)``: the rule's ``(JᵀJ)⁻¹`` over the kept singular values.

    Written once for numpy and ``jax.numpy`` (``xp``); zero columns and zero
    singular values are made safe with ``where`` so a trace never sees NaN.
    """
    norms = xp.linalg.norm(jac, axis=0)
    safe = xp.where(norms > 0, norms, 1.0)
    _, s, vt = xp.linalg.svd(jac / safe, full_matrices=False)
    keep = s > RANK_RTOL * s[0]
    inv_s2 = xp.where(keep, 1.0 / xp.where(keep, s, 1.0) ** 2, 0.0)
    return (vt.T * inv_s2) @ vt / xp.outer(safe, safe), s, norms


def residual_variance(chi2: float, dof: int) -> float | None:
    """``s² = χ²/dof``, or ``None`` when ``dof <= 0`` or ``χ²`` is not finite."""
    return float(chi2) / dof if dof > 0 and np.isfinite(chi2) else None


def uncertainty(jac, names, *, s2: float | None) -> Uncertainty:
    """The rule for the whitened Jacobian ``jac`` ``(n_residuals, n_free)`` of ``names``."""
    jac = np.asarray(jac, dtype=np.float64)
    ident = analyse(jac, names, rtol=RANK_RTOL)
    inf = np.full(len(ident.names), np.inf)
    if s2 is None or jac.size == 0:
        return Uncertainty(None, None, None, ident, inf, s2)
    inv, _, _ = _scaled_inverse(jac, np)
    stderr = np.sqrt(s2 * np.diag(inv))
    if not ident.identifiable:
        unseparated = np.isin(ident.names, ident.unseparated) | (np.diag(inv) == 0)
        return Uncertainty(None, None, None, ident, np.where(unseparated, np.inf, stderr), s2)
    cov = s2 * inv
    return Uncertainty(cov, stderr, cov / np.outer(stderr, stderr), ident, stderr, s2)


def predicted_covariance(problem, theta, *, sigma=None, weights=None) -> Uncertainty:
    """The rule with ``s² = 1``: the covariance of ``problem``'s free terms for a known σ.

    ``sigma`` (per residual, display units) replaces the problem's; the
    Jacobian is taken at ``theta``. This is the covariance the fit would
    report if the residual variance came out at exactly 1.
    """
    from isp_jax.information.jacobian import jacobian  # JAX, loaded by the traced rules only

    jac = jacobian(problem, theta, sigma=sigma, weights=weights)
    return uncertainty(jac, problem.names, s2=1.0)


def traced_residual_variance(chi2, dof):
    """:func:`residual_variance` inside a trace: NaN instead of ``None``."""
    import jax.numpy as jnp

    return jnp.where(dof > 0, chi2 / jnp.maximum(dof, 1), jnp.nan)


def traced_uncertainty(jac, s2) -> dict:
    """The rule inside a trace: ``stderr``, ``cond`` and ``identifiable`` (the rank rule).

    ``stderr`` is NaN where the free set is not identifiable or ``s2`` is not
    finite (a batch has no room for ``None`` per member).
    """
    import jax.numpy as jnp

    inv, s, norms = _scaled_inverse(jac, jnp)
    n_res, n_free = jac.shape
    ok = (n_res >= n_free) & (s[-1] > RANK_RTOL * s[0]) & jnp.all(norms > 0)
    stderr = jnp.where(ok & jnp.isfinite(s2), jnp.sqrt(s2 * jnp.diag(inv)), jnp.nan)
    cond = jnp.where(s[-1] > 0, s[0] / jnp.where(s[-1] > 0, s[-1], 1.0), jnp.inf)
    return {"stderr": stderr, "cond": cond, "identifiable": ok}


def propagate(sensitivity, covariance) -> np.ndarray:
    """Linear propagation of the terms' covariance to derived quantities: the variances.

    ``sensitivity`` is ``d quantity / d theta``, shape ``(..., n_free)`` (e.g. the
    predicted error at each pose of an envelope per arcsec of each term); returns
    ``diag(S C Sᵀ)``, shape ``(...)``, in the quantity's unit squared. Used by the
    prediction bands of a saved model and by the G-optimal design criterion.
    """
    s = np.asarray(sensitivity, dtype=np.float64)
    c = np.asarray(covariance, dtype=np.float64)
    return np.einsum("...i,ij,...j->...", s, c, s)


def mapped_stderr(covariance, names, rows) -> np.ndarray:
    """Standard errors of linear combinations of the terms ``names``: ``rows`` maps each
    derived quantity to ``{term: coefficient}`` (a term not in ``names`` counts 0), e.g. a
    kinematic fit's terms under TPOINT names; ``sqrt(diag(S C Sᵀ))`` by :func:`propagate`."""
    index = {n: k for k, n in enumerate(names)}
    sensitivity = np.zeros((len(rows), len(names)))
    for i, coefficients in enumerate(rows.values()):
        for term, c in coefficients.items():
            if term in index:
                sensitivity[i, index[term]] = c
    return np.sqrt(propagate(sensitivity, covariance))


def traced_propagate(sensitivity, covariance):
    """:func:`propagate` inside a trace (``jax.numpy``; differentiable)."""
    import jax.numpy as jnp

    return jnp.einsum("...i,ij,...j->...", sensitivity, covariance, sensitivity)
