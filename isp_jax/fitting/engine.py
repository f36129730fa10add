"""The solver engine: the solver registry, one solve, its polish, its result code.

What is minimised is ``sqrt(w)·mask·(observed - model)/σ``
(:func:`isp_jax.information.jacobian.weighted_whitened`) by an optimistix
least-squares solver of :data:`SOLVERS`, in float64, with ``throw=False``: a
failed solve is reported through its result (an item of ``optx.RESULTS``),
never raised from inside the compiled code. Termination is optimistix's
elementwise test on the step and on the change of the whitened residuals
against ``atol + rtol·|x|``. Two cost-guarded Gauss-Newton steps then polish
the solution; convergence stays optimistix's verdict. Result codes are read
through optimistix's public API only: ``result == optx.RESULTS.successful``
and ``optx.RESULTS[item]`` for the message. A solve kept across processes
(:func:`compiled`) returns its result by its public name in ``optx.RESULTS``
(:data:`RESULT_NAMES`), which the result helpers read without importing optimistix
unless the solve failed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.fitting.outcome import (  # noqa: F401 (re-exported: the solvers' settings)
    CHORD,
    CHORD_REFRESH,
    CHORD_STEPS,
    CHORD_TOLERANCE,
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    FIXED_GN,
    POLISH_STEPS,
    RESULT_NAMES,
    _message,
    _name,
    _optx,
    check_solver,
    result_message,
    succeeded,
)
from isp_jax.fitting.registry import SOLVERS, Solver
from isp_jax.information.covariance import RANK_RTOL
from isp_jax.information.jacobian import traced_jacobian, weighted_whitened
from isp_jax.runtime.kept import kept_program

__all__ = [
    "Solver",
    "SOLVERS",
    "FIXED_GN",
    "CHORD",
    "RESULT_NAMES",
    "check_solver",
    "solve_one",
    "gauss_newton_fixed",
    "gauss_newton_chord",
    "chord_inverse",
    "compiled",
    "succeeded",
    "result_message",
    "result_messages",
    "result_index",
    "result_from_index",
    "DEFAULT_RTOL",
    "DEFAULT_ATOL",
    "DEFAULT_MAX_STEPS",
    "POLISH_STEPS",
    "CHORD_STEPS",
    "CHORD_TOLERANCE",
    "CHORD_REFRESH",
]


def _gn_step(residual_fn, theta, data, weights):
    """The Gauss-Newton step ``δ`` (``J δ = -r`` by SVD least squares) at ``theta``."""
    jac = traced_jacobian(residual_fn)(theta, data, weights)
    white = weighted_whitened(residual_fn)(theta, (data, weights))
    return jnp.linalg.lstsq(jac, -white)[0]


def _polish(residual_fn, theta, data, weights):
    """Gauss-Newton steps from ``theta``, each kept only if it does not raise the cost;
    returns the polished ``theta`` and the whitened Jacobian of the last step.

    An LM solve stops when an accepted step is small, which a heavily damped
    step near the optimum can be while still short of it (seen: 1e-5 arcsec
    on 30-arcsec terms). A least-squares step ``J δ = -r`` (the pseudo-inverse by SVD:
    minimum norm, safe when rank deficient) lands on the optimum of the local linear
    model; it is kept unless it raises the cost by more than rounding (1e-10 relative).
    The last step's Jacobian, taken where the polish has all but converged (the last
    step moves the terms by rounding), is the one the covariance uses: the fit's
    program holds one Jacobian, inside the loop, where it held one there and one after
    it, and is smaller (fewer HLO instructions), which is what compiling it and loading
    it from the compilation cache cost.
    """
    fn = weighted_whitened(residual_fn)
    jac_fn = traced_jacobian(residual_fn)
    args = (data, weights)

    def step(_, carry):
        theta, white, _ = carry
        jac = jac_fn(theta, data, weights)
        trial = theta - jnp.linalg.pinv(jac) @ white
        trial_white = fn(trial, args)
        # At the optimum the cost is flat to rounding: allow that much increase.
        cost = jnp.sum(white**2)
        better = jnp.sum(trial_white**2) <= cost * (1.0 + 1e-10) + 1e-30
        keep = better & jnp.all(jnp.isfinite(trial))
        return jnp.where(keep, trial, theta), jnp.where(keep, trial_white, white), jac

    white = fn(theta, args)
    jac0 = jnp.zeros((white.shape[0], theta.shape[0]), white.dtype)
    theta, _, jac = jax.lax.fori_loop(0, POLISH_STEPS, step, (theta, white, jac0))
    return theta, jac


def _raw(residual_fn, theta, data):
    return jnp.where(data["mask"] > 0, residual_fn(theta, data), 0.0)


def solve_one(residual_fn, solver: str, rtol: float, atol: float, max_steps: int):
    """``(theta0, data, weights) -> dict``: one optimistix solve and its residuals.

    The solve is followed by :data:`POLISH_STEPS` cost-guarded Gauss-Newton
    steps (:func:`_polish`). The dict holds ``theta``, ``result`` (the
    ``optx.RESULTS`` item), ``steps`` (solver steps), ``raw`` (the masked raw
    residuals at ``theta``), ``jac`` (the whitened Jacobian with these weights at the
    polish's last step, for the covariance) and ``nominal`` (the residuals with every free term 0,
    for the verdict): one compiled program instead of three. Pure and traceable: jit
    it or vmap it. The
    ``Solution`` never leaves the trace (its state is not a JAX type); its
    fields do. The polish improves the value, it never turns a failed solve
    into a converged one.
    """
    fn = weighted_whitened(residual_fn)
    opt = SOLVERS[solver].make(rtol=rtol, atol=atol)

    def run(theta0, data, weights):
        args = (data, weights)
        sol = _optx().least_squares(fn, opt, theta0, args=args, max_steps=max_steps, throw=False)
        theta, jac = _polish(residual_fn, sol.value, data, weights)
        return {
            "theta": theta,
            "result": sol.result,
            "steps": sol.stats["num_steps"],
            "raw": _raw(residual_fn, theta, data),
            "jac": jac,
            "nominal": data["mask"] * residual_fn(jnp.zeros_like(theta), data),
        }

    return run


def gauss_newton_fixed(residual_fn, n_steps: int, rtol: float, atol: float):
    """:func:`solve_one`-like ``(theta0, data, weights) -> dict`` with exactly ``n_steps`` steps.

    No while loop: under ``vmap`` every grid does the same work, so a chunk is
    not held up by its slowest member. Each step solves ``J δ = -r`` by least
    squares (SVD, so a rank-deficient grid does not produce NaN). Successful
    when the last step moved no term by more than ``atol + rtol·max(1, max|θ|)``;
    otherwise ``optx.RESULTS.nonlinear_max_steps_reached``.
    """
    results = _optx().RESULTS

    def run(theta0, data, weights):
        def step(theta, _):
            delta = _gn_step(residual_fn, theta, data, weights)
            return theta + delta, delta

        theta, deltas = jax.lax.scan(step, theta0, length=n_steps)
        # max-norm test: float noise in a step scales with the largest term, not each one
        bound = atol + rtol * jnp.maximum(1.0, jnp.max(jnp.abs(theta)))
        small = jnp.max(jnp.abs(deltas[-1])) <= bound
        return {
            "theta": theta,
            "result": results.where(small, results.successful, results.nonlinear_max_steps_reached),
            "steps": jnp.asarray(n_steps),
            "raw": _raw(residual_fn, theta, data),
        }

    return run


def chord_inverse(residual_fn):
    """``(theta0, data, weights) -> J₀⁺``: the pseudo-inverse the chord steps reuse."""
    jac_fn = traced_jacobian(residual_fn)
    return lambda theta0, data, weights: jnp.linalg.pinv(jac_fn(theta0, data, weights))


def _value_and_jacobian(residual_fn):
    """``(theta, data, weights) -> (r, J)``: the weighted whitened residuals and their
    Jacobian from one forward-mode pass (the residuals are its primal, not computed again)."""
    fn = weighted_whitened(residual_fn)

    def both(theta, data, weights):
        jac, white = jax.jacfwd(lambda t: (fn(t, (data, weights)),) * 2, has_aux=True)(theta)
        return white, jac

    return both


def _normal_inverse(jac):
    """``(J⁺, diag (JᵀJ)⁺)`` by the column-scaled normal equations: an eigendecomposition of
    the ``n_free x n_free`` matrix ``J_sᵀJ_s`` (``J_s = J N⁻¹``, ``N`` the column norms)
    instead of an SVD of ``J``, which costs several times more per grid. Directions of
    relative singular value below :data:`~isp_jax.information.covariance.RANK_RTOL` (the
    rank rule's cut, eigenvalues below its square) are dropped, so a grid whose free set is
    not identifiable takes the minimum-norm step there instead of a NaN one. Squaring the
    condition number costs ``cond²·ε`` relative in the step (``2e-4`` at the rank rule's
    limit, ``3e-12`` on the example), which a Gauss-Newton step tolerates; the covariance
    is the rule's own SVD (:func:`isp_jax.information.covariance.traced_uncertainty`)."""
    norms = jnp.linalg.norm(jac, axis=0)
    safe = jnp.where(norms > 0, norms, 1.0)
    scaled = jac / safe
    lam, vec = jnp.linalg.eigh(scaled.T @ scaled)
    keep = lam > RANK_RTOL**2 * lam[-1]
    inv = (vec * jnp.where(keep, 1.0 / jnp.where(keep, lam, 1.0), 0.0)) @ vec.T
    return (inv @ scaled.T) / safe[:, None], jnp.diag(inv) / safe**2


def gauss_newton_chord(residual_fn, rtol: float, atol: float, chord_steps: int = CHORD_STEPS):
    """``(theta0, data, weights, pinv) -> dict`` for batches: a verified Gauss-Newton solve
    that reuses one Jacobian (the chord method; Kelley, *Solving Nonlinear Equations with
    Newton's Method*, SIAM 2003, §5.4), then Gauss-Newton steps with fresh Jacobians.

    Fixed-length steps (no loop that runs until convergence, so no vmapped member waits for
    another):

    1. ``chord_steps`` steps ``θ <- θ - J₀⁺ r(θ)`` with a given pseudo-inverse ``J₀⁺``
       (:func:`chord_inverse`; a batch shares one, from its first grid): one residual
       and a matrix-vector product per step. Their fixed point solves ``J₀ᵀ r = 0``, near
       but not at the optimum ``Jᵀ r = 0``;
    2. :data:`CHORD_REFRESH` Gauss-Newton steps ``θ <- θ - J⁺ r`` in a loop, each with the
       grid's own Jacobian ``J`` at its point and its residuals from the same pass
       (:func:`_value_and_jacobian`), ``J⁺`` by the scaled normal equations
       (:func:`_normal_inverse`). Gauss-Newton converges linearly here (the residuals are
       not zero): on the benchmark's 1,000 grids (truths ~ N(0, 300"), 5" noise) the
       largest distance to the optimum fell from 0.1 standard errors after the chord to
       1e-3, 1e-5 and 2e-7;
    3. a verifying step ``δ = -J⁺ r`` at the new point with the last ``J⁺``, kept when it
       does not raise the cost (as the single fit's polish).

    The last ``J`` was taken one step back, so ``δ`` measures the distance to the fixed
    point of that ``J``, not to the optimum: their gap is what more Gauss-Newton steps
    would still remove, about ``ρ/(1-ρ)`` times the last step ``s`` (``ρ`` the contraction
    per step, estimated as the ratio of the last two steps in standard errors). On the
    benchmark's 1,000 grids ``ρ`` was 0.012 at most, and ``|δ| + ρ/(1-ρ)|s|`` estimated the
    distance to the optimum at 1.6e-7 standard errors at most (the true largest: 1.6e-7;
    median ratio to it 1.01), where ``|δ|`` alone said 2.5e-11; on 35 grids with 100"
    noise (``ρ`` larger) ``|δ|`` alone passed 28 grids up to 4e-4 standard errors away, the
    estimate one at 1.4e-6, twice the estimated gap none. Successful when the contraction
    ``ρ < 1/2`` (or the last step was below the rounding bound below, then counted whole)
    and every ``|δ_i| + 2ρ/(1-ρ)|s_i|`` is below :data:`CHORD_TOLERANCE` standard errors
    (``sqrt(s² diag (JᵀJ)⁺)``, ``s² = χ²/dof``) or below ``atol + rtol·max(1, max|θ|)``,
    and everything is finite: a success lies within that many standard errors of the
    single fit's optimum. Otherwise ``optx.RESULTS.nonlinear_max_steps_reached``, and
    :func:`isp_jax.fitting.fit_batch` re-solves the grid with optimistix. The dict adds
    ``jac`` (``J``, for the covariance); ``steps`` counts the Gauss-Newton-type steps.
    """
    results = _optx().RESULTS
    fn = weighted_whitened(residual_fn)
    both = _value_and_jacobian(residual_fn)

    def run(theta0, data, weights, pinv):
        def chord(theta, _):
            return theta - pinv @ fn(theta, (data, weights)), None

        def refresh(_, carry):
            theta, last = carry[0], carry[-1]
            white, jac = both(theta, data, weights)
            jac_pinv, diag = _normal_inverse(jac)
            step = -(jac_pinv @ white)
            return theta + step, jac, jac_pinv, diag, last, step

        theta, _ = jax.lax.scan(chord, theta0, length=chord_steps)
        n_res, n_free = data["mask"].shape[-1], theta.shape[0]
        zeros = (jnp.zeros((n_res, n_free)), jnp.zeros((n_free, n_res)), *[jnp.zeros(n_free)] * 3)
        carry = jax.lax.fori_loop(0, CHORD_REFRESH, refresh, (theta, *zeros))
        theta, jac, jac_pinv, diag, before, last = carry
        # the residuals as raw values (the result keeps them), whitened as weighted_whitened does
        raw = _raw(residual_fn, theta, data)
        white = jnp.sqrt(weights) * raw / data["sigma"]
        delta = -(jac_pinv @ white)
        cost = jnp.sum(white**2)
        moved = theta + delta
        moved_raw = _raw(residual_fn, moved, data)
        moved_cost = jnp.sum((jnp.sqrt(weights) * moved_raw / data["sigma"]) ** 2)
        keep = (moved_cost <= cost * (1.0 + 1e-10) + 1e-30) & jnp.all(jnp.isfinite(delta))
        theta, raw = jnp.where(keep, moved, theta), jnp.where(keep, moved_raw, raw)
        dof = jnp.sum((data["mask"] > 0) & (weights > 0)) - n_free
        s2 = jnp.where(dof > 0, cost / jnp.maximum(dof, 1), 1.0)
        sd = jnp.sqrt(s2 * diag)
        # the contraction per step from the last two steps, in standard errors (0/0: none left)
        size_last, size_before = jnp.max(jnp.abs(last) / sd), jnp.max(jnp.abs(before) / sd)
        rate = jnp.where(size_before > 0, size_last / jnp.where(size_before > 0, size_before, 1.0),
                         jnp.where(size_last > 0, jnp.inf, 0.0))  # fmt: skip
        bound = atol + rtol * jnp.maximum(1.0, jnp.max(jnp.abs(theta)))
        settled = jnp.max(jnp.abs(last)) <= bound  # the last step was rounding: no rate to read
        gap = jnp.where(settled, 1.0, 2.0 * rate / (1.0 - jnp.minimum(rate, 0.5))) * jnp.abs(last)
        left = jnp.abs(delta) + gap
        small = jnp.all((left <= CHORD_TOLERANCE * sd) | (left <= bound)) & (settled | (rate < 0.5))
        ok = small & jnp.isfinite(cost) & jnp.all(jnp.isfinite(theta))
        return {
            "theta": theta,
            "result": results.where(ok, results.successful, results.nonlinear_max_steps_reached),
            "steps": jnp.asarray(chord_steps + CHORD_REFRESH + 1),
            "raw": raw,
            "jac": jac,
        }

    return run


def _indexed(run):
    """``run`` with its ``result`` as an index into :data:`RESULT_NAMES` (plain arrays out,
    as an exported program needs; -1 for a result not listed there)."""

    def program(*args):
        out = dict(run(*args))
        result = out.pop("result")
        hits = [jnp.where(result == getattr(_optx().RESULTS, n), i + 1, 0)
                for i, n in enumerate(RESULT_NAMES)]  # fmt: skip
        out["result_index"] = sum(hits) - 1
        return out

    return program


def _restored(out: dict) -> dict:
    """The inverse of :func:`_indexed` on a concrete (unbatched) output: ``result`` is the
    item's public name in ``optx.RESULTS`` (read without importing optimistix)."""
    out = dict(out)
    index = int(out.pop("result_index"))
    if not 0 <= index < len(RESULT_NAMES):
        raise RuntimeError("the solver returned a result that RESULT_NAMES does not list")
    out["result"] = RESULT_NAMES[index]
    return out


@kept_program("solve", maxsize=256, plain=(_indexed, _restored))
def compiled(residual_fn, solver: str, rtol: float, atol: float, max_steps: int):
    """The jitted :func:`solve_one` for one residual function and settings (made once).

    Called with concrete arrays (not under a trace). Where programs are kept
    (:func:`isp_jax.runtime.kept.kept_program`), a residual function of this package runs
    as its exported program, traced once per machine instead of once per process; the
    same StableHLO, so the same numbers. Its ``result`` is then the item's name
    (:func:`_restored`), which the helpers below read as the item.
    """
    return solve_one(residual_fn, solver, float(rtol), float(atol), int(max_steps))


def result_index(result) -> np.ndarray:
    """Per member: the position of its item in :data:`RESULT_NAMES` (-1 when not listed)."""
    if (name := _name(result)) is not None:
        return np.asarray(RESULT_NAMES.index(name), dtype=np.int64)
    index = np.full(np.shape(succeeded(result)), -1, dtype=np.int64)
    for i, name in enumerate(RESULT_NAMES):
        index[np.asarray(result == getattr(_optx().RESULTS, name))] = i
    return index


def result_from_index(index):
    """The inverse of :func:`result_index`: the batched ``optx.RESULTS`` item (numpy)."""
    index = np.asarray(index)
    if index.ndim != 1 or np.any((index < 0) | (index >= len(RESULT_NAMES))):
        raise ValueError("result_from_index needs a 1-D array of positions in RESULT_NAMES")

    def one(i):
        item = _optx().RESULTS.successful
        for k, name in enumerate(RESULT_NAMES[1:], start=1):
            item = _optx().RESULTS.where(i == k, getattr(_optx().RESULTS, name), item)
        return item

    return jax.tree.map(np.asarray, jax.vmap(one)(jnp.asarray(index)))


def result_messages(result) -> tuple[str, ...]:
    """Per member of a batched result: its message, by comparing with each member of RESULTS."""
    out = np.full(np.shape(succeeded(result)), "unknown optimistix result", dtype=object)
    for name in RESULT_NAMES:
        item = getattr(_optx().RESULTS, name)
        out[np.asarray(result == item)] = _message(item)
    return tuple(out.tolist())
