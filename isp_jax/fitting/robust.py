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
``s² = Σ w u²/dof`` (:mod:`isp_jax.information.covariance` on the weighted
Jacobian), an approximation that treats the weights as known.

This module returns the solution, the weights and the verdict of the outer
iteration; :func:`isp_jax.fitting.single.fit` turns them into a ``FitResult``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.errors import InputError
from isp_jax.fitting.engine import compiled, succeeded
from isp_jax.fitting.registry import LOSSES, Loss

__all__ = [
    "Loss",
    "LOSSES",
    "check",
    "weights",
    "default_scale",
    "irls",
    "Reweighted",
    "DOWNWEIGHT_BELOW",
]


DOWNWEIGHT_BELOW = 0.5
MAX_ROUNDS = 100


def _check_loss(loss: str) -> Loss:
    if loss not in LOSSES:
        raise InputError(f"robust={loss!r} is not one of {list(LOSSES)} (or None)")
    return LOSSES[loss]


def weights(loss: str, whitened, scale: float) -> np.ndarray:
    """IRLS weights ``ρ'((u/c)²)`` of the whitened residuals ``u`` for scale ``c``."""
    return _check_loss(loss).weight(np.abs(np.asarray(whitened, dtype=np.float64)) / scale)


def default_scale(loss: str, whitened, mask) -> float:
    """``k·1.4826·median|u|`` over the measured residuals (floored at 1e-9 σ)."""
    used = np.abs(np.asarray(whitened))[np.asarray(mask) > 0]
    return _check_loss(loss).tuning * max(1.4826 * float(np.median(used)), 1e-9)


@dataclass(frozen=True)
class Reweighted:
    """The outcome of :func:`irls`.

    Attributes:
        solved: the last solve's dict (:func:`isp_jax.fitting.engine.solve_one`, numpy).
        weights: the final weights per residual.
        steps: solver steps summed over the rounds.
        unsettled: why the reweighting did not settle, or ``None``.
        downweighted: the residuals with weight below :data:`DOWNWEIGHT_BELOW`.
    """

    solved: dict
    weights: np.ndarray
    steps: int
    unsettled: str | None
    downweighted: tuple[dict, ...]


def _downweighted(problem, w, residuals) -> list[dict]:
    pose_index, lines = problem.info.pose_index, problem.info.lines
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


def check(loss, scale) -> None:
    """InputError for an unknown loss or a scale that is not a positive number."""
    _check_loss(loss)
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise InputError(f"robust_scale={scale!r} must be a positive number (units of sigma)")


def irls(problem, theta0, *, solver, loss, scale, rtol, atol, max_steps) -> Reweighted:
    """IRLS fit of ``problem`` from ``theta0`` (see the module docstring)."""
    check(loss, scale)
    run = compiled(problem.residual_fn, solver, rtol, atol, max_steps)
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
        settled = _settled(solved["theta"], new["theta"], rtol, atol)
        solved = new
        if settled or not succeeded(new["result"]):
            unsettled = None
            break
    w = weights(loss, solved["raw"] / sigma, scale)
    downweighted = tuple(_downweighted(problem, w, solved["raw"]))
    return Reweighted(solved, w, total, unsettled, downweighted)
