"""Models linear in their terms solved as what they are: one factorisation, closed form.

Every TPOINT term is linear in its coefficient, so a pointing fit of TPOINT terms is
the linear least-squares problem ``y ≈ A c`` (``A`` the residuals' derivative by each
term, ``y`` the residuals at zero terms), optionally with a Gaussian prior of precision
``P`` on the coefficients (a ridge; the shrinkage of a regularised sky model).
:func:`solve_linear` solves it with one singular value decomposition of the augmented,
column-scaled matrix ``[A; L]`` (``LᵀL = P``), and everything a caller asks of a fit
comes from that one factorisation ``[A; L] = U S Vᵀ``:

    M = AᵀA + P,   c = M⁻¹ Aᵀ y = V S⁻¹ U_Aᵀ y,   H = A M⁻¹ Aᵀ = U_A U_Aᵀ,

``U_A`` the rows of ``U`` of the observations. The hat matrix's diagonal gives the
exact leave-one-out residuals of a linear (or ridge) fit, ``r_i / (1 - h_ii)``
(no refit), and its trace the effective number of terms. Columns are scaled to unit
norm before the factorisation (the terms' sensitivities differ by orders of
magnitude); singular values below ``rtol`` of the largest (the rank rule of
:mod:`isp_jax.information.identifiability`) are dropped, giving the minimum-norm
solution of a rank-deficient problem and its ``rank``.

numpy float64 only: no JAX, nothing to compile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.information.identifiability import DEFAULT_RTOL

__all__ = ["LinearSolution", "solve_linear"]

# 1 - h_ii below this: the observation alone determines a direction of the terms, and
# the fit without it is undetermined (its leave-one-out residual is NaN).
_LEVERAGE_ONE = 1e-10


@dataclass(frozen=True)
class LinearSolution:
    """The closed-form solution of ``y ≈ A c`` with prior precision ``P``.

    Attributes:
        coef: ``(p,)`` the terms ``M⁻¹ Aᵀ y`` (minimum norm when rank-deficient).
        covariance: ``(p, p)`` ``M⁻¹`` (pseudo-inverse over the kept singular values),
            times ``sigma²`` when ``sigma`` was given.
        residuals: ``(n,)`` ``y - A c`` for every row, masked rows included (theirs
            are predictions of rows the fit did not use).
        hat_diag: ``(n,)`` the hat matrix's diagonal ``h_ii`` (0 for masked rows).
        loo_residuals: ``(n,)`` ``r_i / (1 - h_ii)``: the exact residual of row ``i``
            by the fit without it; NaN where that fit is undetermined.
        rss: the sum of squared residuals of the rows used.
        dof: ``n_used - trace(H)``.
        rank: the number of kept singular values.
        effective_terms: ``trace(H)`` (``rank`` without a prior; less with one).
        used: ``(n,)`` bool, the rows the fit used.
    """

    coef: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray
    hat_diag: np.ndarray
    loo_residuals: np.ndarray
    rss: float
    dof: float
    rank: int
    effective_terms: float
    used: np.ndarray

    @property
    def press(self) -> float:
        """The sum of squared leave-one-out residuals of the rows used (PRESS)."""
        return float(np.sum(self.loo_residuals[self.used] ** 2))


def _prior_root(prior_precision, p: int) -> np.ndarray:
    """``L`` ``(k, p)`` with ``LᵀL = P``; ``P`` given as ``(p, p)`` or its diagonal ``(p,)``."""
    prior = np.asarray(prior_precision, dtype=np.float64)
    if prior.shape == (p,):
        if np.any(prior < 0) or not np.all(np.isfinite(prior)):
            raise ValueError("prior_precision: the diagonal must be finite and >= 0")
        keep = prior > 0
        return np.diag(np.sqrt(prior))[keep]
    if prior.shape != (p, p):
        raise ValueError(f"prior_precision: shape {prior.shape}, expected ({p},) or ({p}, {p})")
    if not np.all(np.isfinite(prior)) or not np.allclose(prior, prior.T, rtol=1e-12, atol=0):
        raise ValueError("prior_precision: the matrix must be finite and symmetric")
    # eigh rather than Cholesky: unpenalised terms make P singular.
    w, v = np.linalg.eigh(prior)
    if w.size and w[0] < -1e-12 * max(w[-1], 0.0):
        raise ValueError("prior_precision: the matrix must be positive semi-definite")
    keep = w > 0
    return np.sqrt(w[keep])[:, None] * v[:, keep].T


def _check(design, y, sigma, mask):
    a = np.asarray(design, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"design: expected a (n, p) matrix, got shape {a.shape}")
    if b.shape != (a.shape[0],):
        raise ValueError(f"y: shape {b.shape}, expected ({a.shape[0]},) to match the design")
    used = np.ones(a.shape[0], bool) if mask is None else np.asarray(mask, dtype=bool)
    if used.shape != b.shape:
        raise ValueError(f"mask: shape {used.shape}, expected {b.shape}")
    if not (np.all(np.isfinite(a[used])) and np.all(np.isfinite(b[used]))):
        raise ValueError("design and y must be finite on the rows used")
    if sigma is not None and not (np.ndim(sigma) == 0 and np.isfinite(sigma) and sigma > 0):
        raise ValueError(
            "sigma: expected one finite noise level > 0 (whiten the design for per-row noise)"
        )
    return a, b, used


def solve_linear(
    design, y, *, sigma=None, prior_precision=None, mask=None, rtol: float = DEFAULT_RTOL
) -> LinearSolution:
    """Solve ``y ≈ design @ c`` (with prior precision ``P``) in one factorisation.

    Args:
        design: ``(n, p)`` the derivative of each observation by each term (raw, or
            whitened by the caller for per-row noise).
        y: ``(n,)`` the observations at zero terms.
        sigma: one noise standard deviation of ``y``; scales the covariance by ``sigma²``.
        prior_precision: ``(p, p)`` or its diagonal ``(p,)``, added to ``AᵀA``
            (0 for an unpenalised term).
        mask: ``(n,)`` bool, True where a row is used (default: all).
        rtol: relative singular value below which a direction is dropped.
    """
    a, b, used = _check(design, y, sigma, mask)
    n, p = a.shape
    root = np.zeros((0, p)) if prior_precision is None else _prior_root(prior_precision, p)
    stacked = np.vstack([a[used], root])
    norms = np.linalg.norm(stacked, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    u, s, vt = np.linalg.svd(stacked / scale, full_matrices=False)
    keep = s > rtol * s[0] if s.size and s[0] > 0 else np.zeros(s.shape, bool)
    u_a, s_k, v_k = u[: int(used.sum()), keep], s[keep], vt[keep].T / scale[:, None]
    coef = v_k @ ((u_a.T @ b[used]) / s_k)
    covariance = (v_k / s_k**2) @ v_k.T * (1.0 if sigma is None else float(sigma) ** 2)
    residuals = b - a @ coef
    hat = np.zeros(n)
    hat[used] = np.sum(u_a**2, axis=1)
    free = 1.0 - hat
    alone = free <= _LEVERAGE_ONE
    loo = np.where(alone, np.nan, residuals / np.where(alone, 1.0, free))
    trace = float(hat.sum())
    return LinearSolution(
        coef=coef,
        covariance=covariance,
        residuals=residuals,
        hat_diag=hat,
        loo_residuals=loo,
        rss=float(np.sum(residuals[used] ** 2)),
        dof=float(used.sum()) - trace,
        rank=int(keep.sum()),
        effective_terms=trace,
        used=used,
    )
