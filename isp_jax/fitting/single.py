"""Weighted least squares of one problem: ``fit(problem) -> FitResult``.

A model linear in its terms (every TPOINT term) is solved as what it is, with numpy and
no JAX: its residuals evaluated in numpy (the same functions the compiled programs
trace), their derivative by each term from the residuals at unit terms, the terms by
:func:`isp_jax.fitting.linear.solve_linear` (:func:`_linear_solve`). Any other model is
solved by :func:`isp_jax.fitting.engine.solve_one` (optimistix, float64, jitted,
``throw=False``: a failed solve is reported in :class:`FitResult`, never raised);
JAX is imported then. Robust losses are :func:`isp_jax.fitting.robust.irls`, the
uncertainty is the one rule of :mod:`isp_jax.information.covariance` (``s²(JᵀJ)⁻¹``,
scaled by the residual variance ``s² = χ²/dof``; nothing is reported when the
free set is not identifiable, and the verdict names the combinations that
cannot be separated, :mod:`isp_jax.information.identifiability`). The batch
version is :func:`isp_jax.fitting.batch.fit_batch`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from isp_jax._arguments import check_number
from isp_jax._float64 import float64
from isp_jax.errors import InputError
from isp_jax.fitting.lack_of_fit import lack_of_fit
from isp_jax.fitting.linear import solve_linear
from isp_jax.fitting.outcome import (
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    check_solver,
    result_message,
    succeeded,
)
from isp_jax.fitting.verdict import plausibility
from isp_jax.information.covariance import residual_variance, uncertainty
from isp_jax.information.identifiability import Identifiability, determined
from isp_jax.kinds import KINDS
from isp_jax.outputs import json_number
from isp_jax.problem import Problem
from isp_jax.stats import compensation_table

__all__ = ["FitResult", "fit", "fit_to_json", "summarise"]


@dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit`, in display units (arcsec).

    Attributes:
        names, units: the free terms and their units, in ``value`` order.
        value: fitted values.
        stderr: standard errors, ``sqrt(diag C)`` with ``C = s²(JᵀJ)⁻¹`` from the
            Jacobian of the whitened residuals at the solution, **scaled by the
            residual variance** ``s² = χ²/dof`` (:mod:`isp_jax.information.covariance`);
            ``None`` when the free set is not identifiable or ``dof == 0``.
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
        identifiability: the verdict (:class:`isp_jax.information.identifiability.Identifiability`).
        downweighted: robust fits: the residuals given weight < 0.5 (dicts with
            ``index, pose, channel, weight, residual``, and ``line`` when known).
        weights: the final robust weights per residual (all 1 without ``robust``).
        problem: the :class:`Problem` fitted.
        require_arcsec: the standard error a term must not exceed to count as
            determined (``None``: the default scale of the determined rule).
        verdict: the plausibility verdict (:mod:`isp_jax.fitting.verdict`).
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
    require_arcsec: float | None = None
    #: the residuals with every free term 0 (the verdict's nominal model), when the solve
    #: gave them; otherwise the verdict evaluates them
    nominal_residuals: np.ndarray | None = None

    @property
    def by_name(self) -> dict[str, float]:
        """Fitted free terms and fixed terms, name -> value (display units)."""
        return dict(zip(self.names, map(float, self.value), strict=True)) | dict(self.problem.fixed)

    @functools.cached_property
    def verdict(self):
        """The plausibility verdict (:func:`isp_jax.fitting.verdict.plausibility`), computed
        once (the result is frozen)."""
        return plausibility(self, require_arcsec=self.require_arcsec)

    def to_json(self) -> dict:
        """The ``fit.json`` dict (strict JSON: no NaN, ``None`` for invalid)."""
        return fit_to_json(self)

    def _title(self) -> str:
        status = "converged" if self.converged else f"NOT converged: {self.message}"
        return (f"FitResult({self.problem.model}, {len(self.names)} free terms, "
                f"{status}, dof={self.dof})")  # fmt: skip

    def _rows(self) -> list[tuple[str, str, str, str]]:
        err = [None] * len(self.names) if self.stderr is None else self.stderr
        rows = zip(self.names, self.value, err, self.units, strict=True)
        return [(n, f"{v:+.4f}", "—" if e is None else f"{e:.4f}", u) for n, v, e, u in rows]

    def __repr__(self) -> str:
        return self._title()

    def summary(self) -> str:
        """A plain-text table of the fitted terms: value, standard error, unit."""
        lines = [self._title(), f"{'term':<24s}{'value':>14s}{'stderr':>12s}  unit"]
        lines += [f"{n:<24s}{v:>14s}{e:>12s}  {u}" for n, v, e, u in self._rows()]
        if self.residual_variance is not None:
            lines.append(f"residual variance chi2/dof = {self.residual_variance:.4g}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        import html

        head = "<tr><th>term</th><th>value</th><th>stderr</th><th>unit</th></tr>"
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
                       for row in self._rows())  # fmt: skip
        return f"<p>{html.escape(self._title())}</p><table>{head}{body}</table>"


def _check_problem(problem: Problem, theta0, max_steps) -> np.ndarray:
    if not isinstance(problem, Problem):
        raise InputError(
            f"fit needs a Problem, got a {type(problem).__name__}: build one with "
            "isp_jax.build_problem(grid_or_run)"
        )
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise InputError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    theta0 = np.asarray(problem.theta0 if theta0 is None else theta0, dtype=np.float64)
    if theta0.shape != (problem.n_params,):
        raise InputError(f"theta0 has shape {theta0.shape}, expected ({problem.n_params},)")
    if not np.all(np.isfinite(theta0)):
        raise InputError("theta0 holds NaN or infinite values")
    if problem.n_params == 0:
        raise InputError("the problem has no free terms to fit")
    if problem.n_used < problem.n_params:
        raise InputError(
            f"{problem.n_used} measured residuals are fewer than the "
            f"{problem.n_params} free terms ({', '.join(problem.names)})"
        )
    return theta0


def _status(result, theta, chi2, dof, unsettled):
    """``(converged, message)`` from the solver's result and sanity of the solution."""
    ok = bool(succeeded(result))
    converged = ok and np.isfinite(chi2) and bool(np.all(np.isfinite(theta)))
    message = result_message(result)
    if ok and not converged:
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
    same_weights=False,
) -> FitResult:
    """Build a :class:`FitResult` from a solution: Jacobian, verdict, covariance.

    ``solved``: the dict of :func:`isp_jax.fitting.engine.solve_one` (numpy);
    ``steps`` overrides its step count (robust fits sum the rounds);
    ``unsettled``: a reason the (robust) outer iteration did not settle, or ``None``.
    ``solved["jac"]`` is used when it was taken with these ``weights`` (``same_weights``).
    """
    theta = np.asarray(solved["theta"], dtype=np.float64)
    steps = int(solved["steps"]) if steps is None else steps
    w = np.asarray(weights, dtype=np.float64)
    if same_weights and "jac" in solved:
        jac = np.asarray(solved["jac"], dtype=np.float64)
    else:
        from isp_jax.information.jacobian import jacobian  # JAX: a robust fit's

        jac = jacobian(problem, theta, weights=w)
    raw = np.asarray(solved["raw"])
    chi2 = float(np.sum((np.sqrt(w) * raw / np.asarray(problem.sigma)) ** 2))
    dof = int(np.sum((np.asarray(problem.mask) > 0) & (w > 0))) - problem.n_params
    s2 = residual_variance(chi2, dof)
    unc = uncertainty(jac, problem.names, s2=s2)
    ident = unc.identifiability
    converged, message = _status(solved["result"], theta, chi2, dof, unsettled)
    return FitResult(
        names=problem.names,
        units=problem.units,
        value=theta,
        stderr=unc.stderr,
        covariance=unc.covariance,
        correlation=unc.correlation,
        converged=converged,
        message=message,
        iterations=int(steps),
        cost=chi2,
        residuals=raw,
        dof=dof,
        residual_variance=s2,
        singular_values=ident.singular_values,
        condition_number=ident.condition_number,
        identifiability=ident,
        problem=problem,
        solver=solver,
        robust=robust,
        downweighted=tuple(downweighted),
        weights=w,
        nominal_residuals=None if "nominal" not in solved else np.asarray(solved["nominal"]),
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
    require_arcsec: float | None = None,
) -> FitResult:
    """Fit ``problem`` by weighted least squares; see the module docstring.

    Args:
        problem: from :func:`isp_jax.build.build_problem` (or any :class:`Problem`).
        solver: a name of :data:`isp_jax.fitting.engine.SOLVERS`: ``"lm"``
            (Levenberg-Marquardt, default), ``"gauss_newton"``, ``"dogleg"``.
        robust: ``None`` or a name of :data:`isp_jax.fitting.robust.LOSSES`
            (iteratively reweighted, see :mod:`isp_jax.fitting.robust`).
        robust_scale: the robust loss's scale in units of σ (whitened residuals);
            default: 1.345 (Huber) or 2.385 (Cauchy) times a robust estimate
            (1.4826·median |r/σ|) of the noise level of the ordinary fit.
        rtol, atol: optimistix termination tolerances on θ (arcsec) and the
            whitened residuals.
        max_steps: solver step limit (per reweighting round).
        theta0: starting point (display units); default ``problem.theta0``.
        require_arcsec: a term counts as determined when its standard error is at
            most this (arcsec); default the scale of
            :func:`isp_jax.information.identifiability.determined`. Used by ``verdict``.

    Returns:
        A :class:`FitResult`; a fit that did not converge has ``converged=False``
        and the reason in ``message`` (nothing is raised for that).
    """
    check_solver(solver)
    theta0 = _check_problem(problem, theta0, max_steps)
    check_number("max_steps", max_steps, low=1, high=1_000_000, integer=True)
    rtol = check_number("rtol", rtol, low=0.0, above=True, high=1.0)
    atol = check_number("atol", atol, low=0.0, high=1.0)
    check_number("require_arcsec", require_arcsec, low=0.0, above=True, null=True)
    check_number("robust_scale", robust_scale, low=0.0, above=True, null=True)
    if require_arcsec is not None:
        determined((), (), None, require_arcsec=require_arcsec)  # checks the value
    result = _fit(problem, theta0, solver, robust, robust_scale, rtol, atol, max_steps)
    return result if require_arcsec is None else replace(result, require_arcsec=require_arcsec)


def _fit(problem, theta0, solver, robust, robust_scale, rtol, atol, max_steps) -> FitResult:
    if robust is not None:
        from isp_jax.fitting.robust import irls  # JAX: iterative reweighting

        out = irls(
            problem,
            theta0,
            solver=solver,
            loss=robust,
            scale=robust_scale,
            rtol=rtol,
            atol=atol,
            max_steps=max_steps,
        )
        return summarise(
            problem,
            out.solved,
            out.weights,
            solver=solver,
            steps=out.steps,
            robust=robust,
            unsettled=out.unsettled,
            downweighted=out.downweighted,
        )
    weights = np.ones(np.shape(problem.mask), dtype=np.float64)
    theta0 = np.asarray(theta0, dtype=np.float64)
    if _is_linear(problem) and (solved := _linear_solve(problem, theta0, weights)):
        return summarise(problem, solved, weights, solver=solver, same_weights=True)
    import jax  # the iterative solve: a model that is not linear in its terms

    from isp_jax.fitting.engine import compiled

    run = compiled(problem.residual_fn, solver, rtol, atol, max_steps)
    # numpy goes straight into the compiled program (jnp.asarray of a numpy array would
    # compile an eager "stage" program per shape in a fresh process)
    solved = jax.tree.map(np.asarray, run(theta0, problem.data, weights))
    return summarise(problem, solved, weights, solver=solver, same_weights=True)


def _is_linear(problem) -> bool:
    """The problem's kind says its residuals are linear in the free terms."""
    kind = KINDS.get(problem.model)
    return bool(getattr(kind, "linear", False))


#: the linear prediction of the whitened residuals at the solution must match their value
#: to this fraction of their size, else the model is solved by the iterative path
_LINEAR_RTOL = 1e-9


def _probe(n: int) -> np.ndarray:
    """The direction (arcsec per term) along which a linear model's Jacobian at the solution
    is checked: every term moved, by unrelated amounts (``±sqrt(k + 2) / 8``)."""
    k = np.arange(n)
    return np.where(k % 2, -1.0, 1.0) * np.sqrt(k + 2.0) / 8.0


def _whitened(problem, weights):
    """``theta -> sqrt(w) mask residual / sigma`` (numpy): evaluated with numpy when the
    problem's residual function is written for it (:attr:`Problem.array_api`), else by the
    compiled program of its residuals."""
    scale = np.sqrt(weights) / np.asarray(problem.sigma, np.float64)

    def whitened(theta):
        return scale * np.asarray(problem.residuals(theta), np.float64)

    return whitened


def _linear_solve(problem, theta0, weights) -> dict | None:
    """A linear model's least-squares solution in one factorisation, as the solver's dict.

    The whitened residuals are evaluated at ``theta0`` and at a unit step of each term
    (numpy: :func:`_whitened`): for a linear model their differences are its Jacobian,
    exactly (a column of the terms' corrections per arcsec). The terms come from
    :func:`isp_jax.fitting.linear.solve_linear`. The residuals at the solution are
    evaluated again and must equal their linear prediction, and so must a step from there
    along :func:`_probe`: None (the iterative solve) when they do not (a model that is not
    linear after all).
    """
    whitened = _whitened(problem, weights)
    value = whitened(theta0)
    steps = theta0 + np.eye(theta0.size)
    jac = np.stack([whitened(t) - value for t in steps], axis=1)
    if not (np.all(np.isfinite(value)) and np.all(np.isfinite(jac))):
        return None
    step = solve_linear(jac, -value).coef
    theta = theta0 + step
    at = whitened(theta)
    # the unit steps' rounding is that of the residuals' size, far below this tolerance
    scale = _LINEAR_RTOL * max(1.0, float(np.max(np.abs(value))))
    # and the same Jacobian at the solution, along a direction mixing every term (a
    # derivative that changed in any term changes along it)
    probe = _probe(theta.size)
    if not (np.allclose(at, value + jac @ step, rtol=0, atol=scale)
            and np.allclose(whitened(theta + probe) - at, jac @ probe, rtol=0,
                            atol=scale * max(1.0, float(np.sum(np.abs(probe)))))):  # fmt: skip
        return None
    sigma = np.asarray(problem.sigma, np.float64)
    return {"theta": theta, "raw": at * sigma, "jac": jac, "steps": 1,
            "result": "successful", "nominal": (value - jac @ theta0) * sigma}  # fmt: skip


def _parameters_json(result: FitResult) -> dict:
    units = result.problem.info.units or {}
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


def fit_to_json(result: FitResult) -> dict:
    """The ``fit.json`` dict of ``result`` (see :meth:`FitResult.to_json`)."""
    problem = result.problem
    table = compensation_table(problem, result)
    verdict = result.verdict
    det = verdict.determination
    corr = None if result.correlation is None else result.correlation.tolist()
    return {
        "model": problem.model,
        "setup": problem.info.setup,
        "source": problem.info.source,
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
        "cost": json_number(result.cost),
        "dof": int(result.dof),
        "residual_variance": json_number(result.residual_variance),
        "sigma_stated": bool(problem.info.sigma_stated),
        "stderr_method": (
            "sqrt(diag(s2 (J^T J)^-1)), J the Jacobian of the whitened residuals at the "
            "solution, scaled by the residual variance s2 = chi2/dof"
        ),
        "singular_values": [float(v) for v in result.singular_values],
        "condition_number": json_number(result.condition_number),
        "identifiability": result.identifiability.to_json() | {"determined": det.to_json()},
        "verdict": verdict.to_json(),
        "dropped_terms": [dict(d) for d in problem.info.dropped_terms or ()],
        "downweighted": [dict(d) for d in result.downweighted],
        "lack_of_fit": None if (test := lack_of_fit(result)) is None else test.to_json(),
    }
