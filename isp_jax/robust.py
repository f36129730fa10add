"""Robust losses for outlier poses, by iteratively reweighted least squares (IRLS).

Method. With whitened residuals ``u_i = mask·r_i/σ_i`` and a scale ``c`` (in
units of σ), a robust fit minimises ``Σ c² ρ((u_i/c)²)`` (scipy's
``least_squares`` convention, so both find the same optimum) with

    Huber:  ρ(z) = z for z ≤ 1,  2√z - 1 otherwise
    Cauchy: ρ(z) = ln(1 + z)

Its stationary points are those of the weighted least-squares problem
``Σ w_i u_i²`` with ``w_i = ρ'((u_i/c)²)`` held at the solution:

    Huber:  w = 1 for |u| ≤ c,  c/|u| otherwise
    Cauchy: w = 1 / (1 + (u/c)²)

IRLS alternates the two: weights from the current residuals, then a full
optimistix solve of the weighted problem started from the current θ,
until θ moves by less than ``atol + rtol·|θ|`` (at most ``MAX_ROUNDS`` rounds).
It is used rather than the ``sqrt(ρ)`` residual transform because the
weights are the diagnostic a metrologist wants: residuals with ``w < 0.5``
are listed as down-weighted.

Default scale: ``c = k·ŝ`` with ``k = 1.345`` (Huber) or ``2.385`` (Cauchy), the
usual 95 %-efficiency constants, and ``ŝ = 1.4826·median|u|`` of the ordinary
fit, a noise estimate that the outliers do not inflate (σ defaults to
1 arcsec, which need not be the noise level).

Standard errors of a robust fit use the final weights: ``s²(JᵀWJ)⁻¹`` with
``s² = Σ w u²/dof``, an approximation that treats the weights as known.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.errors import InputError

__all__ = ["LOSSES", "TUNING", "weights", "robust_fit", "DOWNWEIGHT_BELOW"]

TUNING = {"huber": 1.345, "cauchy": 2.385}
LOSSES = tuple(TUNING)
DOWNWEIGHT_BELOW = 0.5
MAX_ROUNDS = 100


def weights(loss: str, whitened, scale: float) -> np.ndarray:
    """IRLS weights ``ρ'((u/c)²)`` of the whitened residuals ``u`` for scale ``c``."""
    u = np.abs(np.asarray(whitened, dtype=np.float64)) / scale
    if loss == "huber":
        return np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1.0))
    if loss == "cauchy":
        return 1.0 / (1.0 + u**2)
    raise InputError(f"robust={loss!r} is not one of {list(LOSSES)} (or None)")


def default_scale(loss: str, whitened, mask) -> float:
    """``k·1.4826·median|u|`` over the measured residuals (floored at 1e-9 σ)."""
    used = np.abs(np.asarray(whitened))[np.asarray(mask) > 0]
    return TUNING[loss] * max(1.4826 * float(np.median(used)), 1e-9)


def _downweighted(problem, w, residuals) -> list[dict]:
    meta = problem.meta
    pose_index = meta.get("pose_index")
    lines = meta.get("lines")
    rows = np.flatnonzero((w < DOWNWEIGHT_BELOW) & (np.asarray(problem.mask) > 0))
    out = []
    for i in rows:
        pose = int(pose_index[i]) if pose_index is not None else int(i)
        entry = {
            "index": int(i),
            "pose": pose,
            "channel": str(np.asarray(problem.channels)[i]),
            "weight": float(w[i]),
            "residual": float(residuals[i]),
        }
        if lines is not None:
            entry["line"] = int(lines[pose])
        out.append(entry)
    return out


def _settled(theta, new, rtol, atol) -> bool:
    return bool(np.all(np.abs(new - theta) <= atol + rtol * np.abs(new)))


def _check(loss, scale) -> None:
    if loss not in TUNING:
        raise InputError(f"robust={loss!r} is not one of {list(LOSSES)} (or None)")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise InputError(f"robust_scale={scale!r} must be a positive number (units of sigma)")


def robust_fit(problem, theta0, *, solver, loss, scale, rtol, atol, max_steps):
    """IRLS fit (see the module docstring); returns a :class:`isp_jax.fit.FitResult`."""
    from isp_jax.fit import _compiled, summarise

    _check(loss, scale)
    run = _compiled(problem.residual_fn, solver, rtol, atol, max_steps)
    data = jax.tree.map(jnp.asarray, problem.data)
    sigma = np.asarray(problem.sigma)

    def solve(theta, w):
        return jax.tree.map(np.asarray, run(jnp.asarray(theta), data, jnp.asarray(w)))

    solved = solve(theta0, np.ones(sigma.shape))
    total = int(solved["steps"])
    if scale is None:
        scale = default_scale(loss, solved["raw"] / sigma, problem.mask)
    unsettled = f"robust reweighting did not settle in {MAX_ROUNDS} rounds"
    for _ in range(MAX_ROUNDS):
        w = weights(loss, solved["raw"] / sigma, scale)
        new = solve(solved["theta"], w)
        total += int(new["steps"])
        done = _settled(solved["theta"], new["theta"], rtol, atol) or int(new["code"]) != 0
        solved = new
        if done:
            unsettled = None
            break
    w = weights(loss, solved["raw"] / sigma, scale)
    return summarise(
        problem,
        solved,
        w,
        solver=solver,
        steps=total,
        robust=loss,
        unsettled=unsettled,
        downweighted=_downweighted(problem, w, solved["raw"]),
    )
