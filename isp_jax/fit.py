"""Weighted least squares with optimistix: ``fit(problem) -> FitResult``.

What is minimised is ``problem.whitened(theta) = mask·(observed - model)/σ``
(per-channel σ from ``build_problem``), by optimistix Levenberg-Marquardt
(default), Gauss-Newton or Dogleg, in float64, jitted, with ``throw=False``
(a failed solve is reported in :class:`FitResult`, never raised from inside
the compiled code). Termination: optimistix's elementwise test on the step
and on the change of the whitened residuals against ``atol + rtol·|x|``.
Then two cost-guarded Gauss-Newton steps polish the solution (an LM solve can
stop on a small damped step short of the optimum); ``converged`` is still
optimistix's verdict.

Uncertainty. At the solution ``θ̂``, ``J`` is the Jacobian of the whitened
residuals. The covariance reported is

    C = s² (JᵀJ)⁻¹,   s² = χ²/dof,   χ² = Σ whitened²,   dof = n_used - n_free,

i.e. the standard errors are those of ``(JᵀJ)⁻¹`` **scaled by the residual
variance** ``s²`` (the reduced χ²): with the default σ = 1 arcsec they are
then right whatever the true noise level, on the assumption that the model
is right and the noise is white. When the free set is not identifiable from
the grid (see :mod:`isp_jax.identifiability`) no standard error, covariance
or correlation is reported (they are ``None``) and the verdict names the
combinations that cannot be separated.

Robust losses (:mod:`isp_jax.robust`) are by iteratively reweighted least
squares; the batch version is :func:`isp_jax.fit_batch.fit_batch`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from isp_jax._float64 import float64
from isp_jax.errors import InputError
from isp_jax.identifiability import Identifiability, analyse, jacobian_fn, weighted_whitened
from isp_jax.problem import Problem

# ``fit_batch`` and ``BatchFitResult`` are importable from here too (lazily, see the end).
__all__ = ["FitResult", "fit", "SOLVERS"]

SOLVERS = {
    "lm": optx.LevenbergMarquardt,
    "gauss_newton": optx.GaussNewton,
    "dogleg": optx.Dogleg,
}
DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-10
DEFAULT_MAX_STEPS = 256

_COMPILED: dict[tuple, Any] = {}


def check_solver(solver: str) -> None:
    """InputError naming the valid solvers when ``solver`` is unknown."""
    if solver not in SOLVERS:
        raise InputError(f"solver={solver!r} is not one of {sorted(SOLVERS)}")


POLISH_STEPS = 2


def _gn_step(fn, theta, args):
    """The Gauss-Newton step ``δ`` (``J δ = -r`` by SVD least squares) at ``theta``."""
    return jnp.linalg.lstsq(jax.jacfwd(fn)(theta, args), -fn(theta, args))[0]


def _polish(fn, theta, args):
    """Gauss-Newton steps from ``theta``, each kept only if it does not raise the cost.

    An LM solve stops when an accepted step is small, which a heavily damped
    step near the optimum can be while still short of it (seen: 1e-5 arcsec
    on 30-arcsec terms). A least-squares step ``J δ = -r`` (SVD: minimum norm,
    safe when rank deficient) lands on the optimum of the local linear model;
    it is kept unless it raises the cost by more than rounding (1e-10 relative).
    """

    def step(_, theta):
        delta = _gn_step(fn, theta, args)
        # At the optimum the cost is flat to rounding: allow that much increase.
        cost = jnp.sum(fn(theta, args) ** 2)
        better = jnp.sum(fn(theta + delta, args) ** 2) <= cost * (1.0 + 1e-10) + 1e-30
        return jnp.where(better & jnp.all(jnp.isfinite(delta)), theta + delta, theta)

    return jax.lax.fori_loop(0, POLISH_STEPS, step, theta)


def solve_one(residual_fn, solver: str, rtol: float, atol: float, max_steps: int):
    """``(theta0, data, weights) -> dict``: one optimistix solve and its residuals.

    The solve is followed by :data:`POLISH_STEPS` cost-guarded Gauss-Newton
    steps (:func:`_polish`). The dict holds ``theta``, ``code`` (optimistix
    result code, 0 = success), ``steps`` (solver steps) and ``raw`` (the
    masked raw residuals at ``theta``). Pure and traceable: jit it or vmap it.
    The ``Solution`` never leaves the trace (its state is not a JAX type); only
    its fields do. Convergence is optimistix's verdict alone: the polish
    improves the value, it never turns a failed solve into a converged one.
    """
    fn = weighted_whitened(residual_fn)
    opt = SOLVERS[solver](rtol=rtol, atol=atol)

    def run(theta0, data, weights):
        args = (data, weights)
        sol = optx.least_squares(fn, opt, theta0, args=args, max_steps=max_steps, throw=False)
        theta = _polish(fn, sol.value, args)
        raw = jnp.where(data["mask"] > 0, residual_fn(theta, data), 0.0)
        # The result is an equinox enumeration item; its integer code travels out of jit.
        return {
            "theta": theta,
            "code": sol.result._value,
            "steps": sol.stats["num_steps"],
            "raw": raw,
        }

    return run


def _compiled(residual_fn, solver, rtol, atol, max_steps):
    """The jitted solve for one residual function and settings (cached)."""
    key = (residual_fn, solver, float(rtol), float(atol), int(max_steps))
    if key not in _COMPILED:
        _COMPILED[key] = jax.jit(solve_one(residual_fn, solver, rtol, atol, max_steps))
    return _COMPILED[key]


def result_message(code: int) -> str:
    """optimistix's message for a result code (``"converged"`` for success)."""
    # equinox enumerations keep their messages in a class-level list indexed by code.
    return optx.RESULTS._index_to_message[int(code)] or "converged"


@dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit`, in display units (arcsec).

    Attributes:
        names, units: the free terms and their units, in ``value`` order.
        value: fitted values.
        stderr: standard errors, ``sqrt(diag C)`` with ``C = s²(JᵀJ)⁻¹`` from the
            Jacobian of the whitened residuals at the solution, **scaled by the
            residual variance** ``s² = χ²/dof``; ``None`` when the free set is not
            identifiable or ``dof == 0`` (no meaningless numbers are reported).
        covariance, correlation: ``C`` and ``C_ij/sqrt(C_ii C_jj)``; ``None`` likewise.
        converged: the solver reported success, the cost is finite, and (robust
            fits) the reweighting settled.
        message: ``"converged"`` or the reason it did not.
        iterations: solver steps (summed over reweighting rounds for robust fits).
        cost: ``χ² = Σ (w·)whitened²`` at the solution.
        residuals: raw residuals (observed - model), arcsec, 0 where not measured.
        dof: measured residuals minus free terms.
        residual_variance: ``χ²/dof`` (``None`` when ``dof == 0``).
        singular_values, condition_number: of the column-scaled whitened Jacobian.
        identifiability: the verdict (:class:`isp_jax.identifiability.Identifiability`).
        downweighted: robust fits: the residuals given weight < 0.5 (dicts with
            ``index, pose, channel, weight, residual``, and ``line`` when known).
        weights: the final robust weights per residual (all 1 without ``robust``).
        problem: the :class:`Problem` fitted.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    value: np.ndarray
    stderr: np.ndarray | None
    covariance: np.ndarray | None
    correlation: np.ndarray | None
    converged: bool
    message: str
    iterations: int
    cost: float
    residuals: np.ndarray
    dof: int
    residual_variance: float | None
    singular_values: np.ndarray
    condition_number: float
    identifiability: Identifiability
    problem: Problem
    solver: str = "lm"
    robust: str | None = None
    downweighted: tuple[dict, ...] = ()
    weights: np.ndarray | None = None

    @property
    def by_name(self) -> dict[str, float]:
        """Fitted free terms and fixed terms, name -> value (display units)."""
        return dict(zip(self.names, map(float, self.value), strict=True)) | dict(self.problem.fixed)

    def to_json(self) -> dict:
        """The ``fit.json`` dict of issue 4 (strict JSON: no NaN, ``None`` for invalid)."""
        return fit_to_json(self)


def _covariance(jac: np.ndarray, scale2: float | None, ident: Identifiability):
    """``(C, stderr, correlation)`` or three ``None`` when they would be meaningless."""
    if scale2 is None or not ident.identifiable:
        return None, None, None
    norms = np.linalg.norm(jac, axis=0)
    u, s, vt = np.linalg.svd(jac / norms, full_matrices=False)
    inv_scaled = (vt.T / s**2) @ vt
    cov = scale2 * inv_scaled / np.outer(norms, norms)
    stderr = np.sqrt(np.diag(cov))
    return cov, stderr, cov / np.outer(stderr, stderr)


def _check_problem(problem: Problem, theta0) -> np.ndarray:
    theta0 = np.asarray(problem.theta0 if theta0 is None else theta0, dtype=np.float64)
    if theta0.shape != (problem.n_params,):
        raise InputError(f"theta0 has shape {theta0.shape}, expected ({problem.n_params},)")
    if problem.n_params == 0:
        raise InputError("the problem has no free terms to fit")
    if problem.n_used < problem.n_params:
        raise InputError(
            f"{problem.n_used} measured residuals are fewer than the "
            f"{problem.n_params} free terms ({', '.join(problem.names)})"
        )
    return theta0


def _status(code: int, theta, chi2, dof, unsettled):
    """``(converged, message)`` from the solver code and sanity of the solution."""
    converged = code == 0 and np.isfinite(chi2) and bool(np.all(np.isfinite(theta)))
    message = result_message(code)
    if code == 0 and not converged:
        message = "the solution or the cost is not finite"
    if unsettled is not None:
        converged, message = False, unsettled
    if dof <= 0:
        message += "; no degrees of freedom left: standard errors not reported"
    return converged, message


def summarise(
    problem,
    solved,
    weights,
    *,
    solver,
    steps=None,
    robust=None,
    unsettled=None,
    downweighted=(),
) -> FitResult:
    """Build a :class:`FitResult` from a solution: Jacobian, SVD, verdict, covariance.

    ``solved``: the dict of :func:`solve_one` (numpy); ``steps`` overrides its
    step count (robust fits sum the rounds); ``unsettled``: a reason the
    (robust) outer iteration did not settle, or ``None``.
    """
    theta, code = np.asarray(solved["theta"]), int(solved["code"])
    steps = int(solved["steps"]) if steps is None else steps
    data = jax.tree.map(jnp.asarray, problem.data)
    w = np.asarray(weights, dtype=np.float64)
    jac = np.asarray(jacobian_fn(problem.residual_fn)(jnp.asarray(theta), data, jnp.asarray(w)))
    raw = np.asarray(solved["raw"])
    white = np.sqrt(w) * raw / np.asarray(problem.sigma)
    chi2 = float(np.sum(white**2))
    n_eff = int(np.sum((np.asarray(problem.mask) > 0) & (np.asarray(weights) > 0)))
    dof = n_eff - problem.n_params
    ident = analyse(jac, problem.names)
    scale2 = chi2 / dof if dof > 0 and np.isfinite(chi2) else None
    cov, stderr, corr = _covariance(jac, scale2, ident)
    converged, message = _status(code, theta, chi2, dof, unsettled)
    return FitResult(
        names=problem.names,
        units=problem.units,
        value=np.asarray(theta, dtype=np.float64),
        stderr=stderr,
        covariance=cov,
        correlation=corr,
        converged=converged,
        message=message,
        iterations=int(steps),
        cost=chi2,
        residuals=raw,
        dof=dof,
        residual_variance=scale2,
        singular_values=ident.singular_values,
        condition_number=ident.condition_number,
        identifiability=ident,
        problem=problem,
        solver=solver,
        robust=robust,
        downweighted=tuple(downweighted),
        weights=np.asarray(weights, dtype=np.float64),
    )


@float64
def fit(
    problem: Problem,
    *,
    solver: str = "lm",
    robust: str | None = None,
    robust_scale: float | None = None,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
    theta0=None,
) -> FitResult:
    """Fit ``problem`` by weighted least squares; see the module docstring.

    Args:
        problem: from :func:`isp_jax.build.build_problem` (or any :class:`Problem`).
        solver: ``"lm"`` (Levenberg-Marquardt, default), ``"gauss_newton"``, ``"dogleg"``.
        robust: ``None``, ``"huber"`` or ``"cauchy"`` (iteratively reweighted, see
            :mod:`isp_jax.robust`).
        robust_scale: the robust loss's scale in units of σ (whitened residuals);
            default: 1.345 (Huber) or 2.385 (Cauchy) times a robust estimate
            (1.4826·median |r/σ|) of the noise level of the ordinary fit.
        rtol, atol: optimistix termination tolerances on θ (arcsec) and the
            whitened residuals.
        max_steps: solver step limit (per reweighting round).
        theta0: starting point (display units); default ``problem.theta0``.

    Returns:
        A :class:`FitResult`; a fit that did not converge has ``converged=False``
        and the reason in ``message`` (nothing is raised for that).
    """
    check_solver(solver)
    theta0 = _check_problem(problem, theta0)
    if robust is not None:
        from isp_jax.robust import robust_fit

        return robust_fit(
            problem,
            theta0,
            solver=solver,
            loss=robust,
            scale=robust_scale,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
        )
    run = _compiled(problem.residual_fn, solver, rtol, atol, max_steps)
    data = jax.tree.map(jnp.asarray, problem.data)
    weights = jnp.ones_like(jnp.asarray(problem.mask, dtype=jnp.float64))
    solved = jax.tree.map(np.asarray, run(jnp.asarray(theta0), data, weights))
    return summarise(problem, solved, weights, solver=solver)


def _parameters_json(result: FitResult) -> dict:
    units = result.problem.meta.get("units", {})
    params = {}
    for i, name in enumerate(result.names):
        err = None if result.stderr is None else float(result.stderr[i])
        params[name] = {
            "value": float(result.value[i]),
            "stderr": err,
            "unit": result.units[i],
            "free": True,
        }
    for name, value in result.problem.fixed.items():
        params[name] = {
            "value": float(value),
            "stderr": None,
            "unit": units.get(name, "arcsec"),
            "free": False,
        }
    return params


def _finite(x):
    return float(x) if x is not None and np.isfinite(x) else None


def fit_to_json(result: FitResult) -> dict:
    """The ``fit.json`` dict of issue 4 for ``result`` (see :meth:`FitResult.to_json`)."""
    from isp_jax.stats import compensation_table

    problem = result.problem
    table = compensation_table(problem, result)
    corr = None if result.correlation is None else result.correlation.tolist()
    return {
        "model": problem.model,
        "setup": problem.meta.get("setup"),
        "source": problem.meta.get("source"),
        "converged": bool(result.converged),
        "message": result.message,
        "iterations": int(result.iterations),
        "solver": result.solver,
        "robust": result.robust,
        "parameters": _parameters_json(result),
        "correlation": {"names": list(result.names), "matrix": corr},
        "residuals": {
            ch: {stage: st.to_json() for stage, st in stages.items()}
            for ch, stages in table.items()
        },
        "cost": _finite(result.cost),
        "dof": int(result.dof),
        "residual_variance": _finite(result.residual_variance),
        "stderr_method": (
            "sqrt(diag(s2 (J^T J)^-1)), J the Jacobian of the whitened residuals at the "
            "solution, scaled by the residual variance s2 = chi2/dof"
        ),
        "singular_values": [float(v) for v in result.singular_values],
        "condition_number": _finite(result.condition_number),
        "identifiability": result.identifiability.to_json(),
        "downweighted": [dict(d) for d in result.downweighted],
    }


def __getattr__(name: str):
    # fit_batch lives in its own module (it imports this one); re-exported lazily.
    if name in ("fit_batch", "BatchFitResult"):
        from isp_jax import fit_batch as _batch

        return getattr(_batch, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
