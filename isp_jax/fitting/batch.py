"""The same fit over a stack of grids: one jitted, vmapped call per chunk.

``fit_batch(problem, data_stack)`` fits ``problem``'s model to every grid of
``data_stack`` (a dict pytree of ``problem.data``'s structure, in which a leaf
with one more leading axis than ``problem.data``'s is per grid and a leaf of
the same shape is shared by all grids: e.g. stacked readouts, shared poses).

Each chunk of ``chunk_size`` grids is one compiled call: the solve
(:func:`isp_jax.fitting.engine.solve_one`, ``throw=False``), the Jacobian at
the solution and the covariance rule of :mod:`isp_jax.information.covariance`
(its traced entry: the formula and constants of :func:`isp_jax.fitting.fit`,
``s²(JᵀJ)⁻¹`` scaled by the residual variance ``s² = χ²/dof``). The
last chunk is padded by repeating its last grid, so every call reuses one
compiled program (a batch of fewer than :data:`SMALL_BATCH` grids is padded to that
many). A vmapped optimistix loop runs until the slowest member of
its chunk stops, which is why chunks are kept to about a thousand.

Per grid: ``value``, ``stderr``, ``converged``, ``iterations``, ``cost``,
``residual_variance``, ``condition_number``, ``identifiable`` and a message.
Under ``jax.distributed`` (several processes) the same call runs unchanged: every
process fits its own contiguous share of the grids on its local device and the
per-grid results are gathered with ``process_allgather``, so each process returns
the whole :class:`BatchFitResult` (tested with two CPU processes). The grids are not
sharded over several devices of one process: on the CPU that deadlocks (0 % CPU,
two devices, even in the chord solve, which has no while loop: the LAPACK calls of
both devices inside one process; ``--xla_cpu_multi_thread_eigen=false`` and
``OPENBLAS_NUM_THREADS=1`` do not help), so a CPU cluster runs one process per core.

Where a grid's free set is not identifiable (relative singular value below
:data:`isp_jax.information.covariance.RANK_RTOL`) its ``stderr`` row is NaN and
``identifiable`` is False (NaN also where ``dof`` is 0): a batch has no room
for ``None`` per grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax._float64 import float64
from isp_jax.errors import InputError
from isp_jax.fitting.engine import (
    CHORD,
    DEFAULT_ATOL,
    DEFAULT_MAX_STEPS,
    DEFAULT_RTOL,
    FIXED_GN,
    check_solver,
    chord_inverse,
    gauss_newton_chord,
    gauss_newton_fixed,
    result_from_index,
    result_index,
    result_messages,
    solve_one,
    succeeded,
)
from isp_jax.information.covariance import traced_residual_variance, traced_uncertainty
from isp_jax.information.jacobian import traced_jacobian
from isp_jax.problem import Problem
from isp_jax.runtime.caches import BoundedDict

__all__ = ["BatchFitResult", "fit_batch", "DEFAULT_CHUNK", "DEFAULT_FIXED_STEPS", "FIXED_GN"]

DEFAULT_CHUNK = 1000
DEFAULT_FIXED_STEPS = 6
#: grids per compiled call of the fallback re-solve (one compiled size for any count)
FALLBACK_CHUNK = 64
#: grids per compiled call of a batch smaller than this (one compiled size for them all)
SMALL_BATCH = 8
_BATCHED = BoundedDict(64)


@dataclass(frozen=True)
class BatchFitResult:
    """Per-grid results of :func:`fit_batch` (leading axis: the grid).

    Attributes:
        names, units: the free terms.
        value, stderr: ``(n_grids, n_free)``, display units; ``stderr`` is NaN
            on grids whose free set is not identifiable or whose ``dof`` is 0.
        converged: ``(n_grids,)`` bool: solver success and a finite cost.
        iterations, cost, residual_variance, condition_number, identifiable:
            ``(n_grids,)``, as in :class:`isp_jax.fitting.FitResult`.
        result: the solver's ``optx.RESULTS`` item, batched over the grids.
        solver: the solver used.
        refitted: ``(n_grids,)`` bool: the chord solver did not verify this grid and
            the ``fallback`` optimistix solver re-solved it (its values, verdict and
            iterations are then the fallback's).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    value: np.ndarray
    stderr: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    cost: np.ndarray
    residual_variance: np.ndarray
    condition_number: np.ndarray
    identifiable: np.ndarray
    result: Any
    solver: str
    refitted: np.ndarray

    def __len__(self) -> int:
        return int(self.value.shape[0])

    @property
    def messages(self) -> tuple[str, ...]:
        """Per grid: ``"converged"`` or the solver's reason."""
        return result_messages(self.result)

    def normalised_errors(self, truth) -> np.ndarray:
        """``(value - truth) / stderr`` per grid and term (``truth``: ``(n_free,)`` or per grid)."""
        return (self.value - np.asarray(truth, dtype=np.float64)) / self.stderr


def _uncertainty(jac, raw, data, weights, n_params):
    """The covariance rule of one grid inside the trace (see the module docstring)."""
    chi2 = jnp.sum((jnp.sqrt(weights) * raw / data["sigma"]) ** 2)
    dof = jnp.sum((data["mask"] > 0) & (weights > 0)) - n_params
    s2 = traced_residual_variance(chi2, dof)
    return {"cost": chi2, "s2": s2} | traced_uncertainty(jac, s2)


def _batched(problem: Problem, in_axes, solver, rtol, atol, max_steps):
    key = (problem.residual_fn, str(in_axes), solver, rtol, atol, max_steps, problem.n_params)
    if key in _BATCHED:
        return _BATCHED[key]
    jac_fn = traced_jacobian(problem.residual_fn)

    def finish(out, data, weights):
        out.pop("nominal", None)  # the single fit's verdict input: not kept per grid
        jac = out.pop("jac") if "jac" in out else jac_fn(out["theta"], data, weights)
        raw = out.pop("raw")  # for the cost: the residuals themselves are not kept per grid
        return out | _uncertainty(jac, raw, data, weights, problem.n_params)

    if solver == CHORD:
        run = gauss_newton_chord(problem.residual_fn, rtol, atol)
        start = chord_inverse(problem.residual_fn)

        def chunk(theta0, data, weights):
            # one J₀⁺ per chunk, at its first grid: the chord steps only need an approximation
            leaves, tree = jax.tree.flatten(data)
            flat_axes = tree.flatten_up_to(in_axes)
            first = tree.unflatten(
                [x if a is None else x[0] for x, a in zip(leaves, flat_axes, strict=True)]
            )
            pinv = start(theta0[0], first, weights[0])
            one = lambda t, d, w: finish(run(t, d, w, pinv), d, w)  # noqa: E731
            return jax.vmap(one, in_axes=(0, in_axes, 0))(theta0, data, weights)

        _BATCHED[key] = jax.jit(chunk)
        return _BATCHED[key]
    if solver == FIXED_GN:
        run = gauss_newton_fixed(problem.residual_fn, max_steps, rtol, atol)
    else:
        run = solve_one(problem.residual_fn, solver, rtol, atol, max_steps)
    one = lambda t, d, w: finish(run(t, d, w), d, w)  # noqa: E731
    _BATCHED[key] = jax.jit(jax.vmap(one, in_axes=(0, in_axes, 0)))
    return _BATCHED[key]


def _batch_axes(reference, stack):
    """``(treedef, leaves, axes, n_grids)``: axis 0 for per-grid leaves, None for shared ones."""
    ref_leaves, treedef = jax.tree.flatten(reference)
    try:
        leaves = treedef.flatten_up_to(stack)
    except (ValueError, TypeError) as err:
        raise InputError(f"data_stack must have the structure of problem.data: {err}") from None
    axes, sizes = [], set()
    for ref, leaf in zip(ref_leaves, leaves, strict=True):
        ref_shape, shape = np.shape(ref), np.shape(leaf)
        if shape == ref_shape:
            axes.append(None)
        elif shape[1:] == ref_shape:
            axes.append(0)
            sizes.add(shape[0])
        else:
            raise InputError(f"data_stack leaf of shape {shape} does not match {ref_shape}")
    if len(sizes) != 1:
        raise InputError(f"data_stack needs one common leading (grid) axis; found {sorted(sizes)}")
    return treedef, leaves, axes, sizes.pop()


def _rows(leaf, start: int, stop: int, size: int):
    """Rows ``start:stop`` of ``leaf``, padded to ``size`` by repeating the last row."""
    rows = np.asarray(leaf)[start:stop]
    pad = [(0, size - rows.shape[0])] + [(0, 0)] * (rows.ndim - 1)
    return np.pad(rows, pad, mode="edge")  # numpy into the program: no eager "stage" compile


def _chunk(treedef, leaves, axes, start, stop, size):
    chunk = [
        np.asarray(leaf) if axis is None else _rows(leaf, start, stop, size)
        for leaf, axis in zip(leaves, axes, strict=True)
    ]
    return treedef.unflatten(chunk)


def _theta0_stack(problem: Problem, theta0, n: int) -> np.ndarray:
    theta0 = np.asarray(problem.theta0 if theta0 is None else theta0, dtype=np.float64)
    if theta0.shape == (problem.n_params,):
        return np.broadcast_to(theta0, (n, problem.n_params))
    if theta0.shape == (n, problem.n_params):
        return theta0
    raise InputError(f"theta0 has shape {theta0.shape}; expected ({problem.n_params},) or "
                     f"({n}, {problem.n_params})")  # fmt: skip


def _solve_all(call, treedef, leaves, axes, starts, n: int, size: int, n_res: int) -> dict:
    """``call`` chunk by chunk over the ``n`` grids; the per-grid outputs as numpy arrays.

    The next chunk is dispatched before the previous one is copied back (JAX dispatches
    asynchronously), so the host's slicing and padding overlap the solve.
    """
    parts, pending = [], None
    ones = np.ones((size, n_res))
    for start in range(0, n, size):
        stop = min(start + size, n)
        data = _chunk(treedef, leaves, axes, start, stop, size)
        current = call(_rows(starts, start, stop, size), data, ones)
        if pending is not None:
            parts.append(jax.tree.map(np.asarray, pending))
        pending = current
    parts.append(jax.tree.map(np.asarray, pending))
    return jax.tree.map(lambda *chunks: np.concatenate(chunks)[:n], *parts)


def _refit(cat, bad, call, treedef, leaves, axes, starts, size: int, n_res: int) -> dict:
    """Re-solve the grids ``bad`` with ``call`` and put their results into ``cat``."""
    idx = np.flatnonzero(bad)
    sub = [
        leaf if axis is None else np.asarray(leaf)[idx]
        for leaf, axis in zip(leaves, axes, strict=True)
    ]
    again = _solve_all(call, treedef, sub, axes, starts[idx], idx.size, size, n_res)

    def put(full, part):
        full = np.array(full)
        full[idx] = part
        return full

    return jax.tree.map(put, cat, again)


def _collect(cat, problem, solver, refitted) -> BatchFitResult:
    converged = succeeded(cat["result"]) & np.isfinite(cat["cost"])
    converged &= np.all(np.isfinite(cat["theta"]), axis=1)
    return BatchFitResult(
        names=problem.names,
        units=problem.units,
        value=cat["theta"],
        stderr=cat["stderr"],
        converged=converged,
        iterations=cat["steps"].astype(np.int64),
        cost=cat["cost"],
        residual_variance=cat["s2"],
        condition_number=cat["cond"],
        identifiable=cat["identifiable"].astype(bool),
        result=cat["result"],
        solver=solver,
        refitted=refitted,
    )


@float64
def fit_batch(
    problem: Problem,
    data_stack,
    *,
    solver: str = CHORD,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    max_steps: int = DEFAULT_MAX_STEPS,
    chunk_size: int = DEFAULT_CHUNK,
    theta0=None,
    fixed_steps: int = DEFAULT_FIXED_STEPS,
    fallback: str = "lm",
) -> BatchFitResult:
    """Fit ``problem``'s model to each grid of ``data_stack``; see the module docstring.

    Args:
        problem: the model (its ``residual_fn``, names and structure of ``data``).
        data_stack: ``problem.data``'s pytree with a leading grid axis on the
            per-grid leaves (shared leaves keep ``problem.data``'s shape).
        solver: ``"chord"`` (default): the verified chord Gauss-Newton solve
            (:func:`isp_jax.fitting.engine.gauss_newton_chord`), within
            :data:`~isp_jax.fitting.engine.CHORD_TOLERANCE` standard errors of the
            single fit's optimum where it succeeds, every other grid re-solved by
            ``fallback``; a solver of :data:`isp_jax.fitting.SOLVERS` (optimistix,
            the single fit's solve, vmapped); or ``"gauss_newton_fixed"``: exactly
            ``fixed_steps`` Gauss-Newton steps, no convergence test beyond the last
            step's size (:func:`isp_jax.fitting.engine.gauss_newton_fixed`).
        rtol, atol, max_steps: as in :func:`isp_jax.fitting.fit`.
        chunk_size: grids per compiled call.
        theta0: start, ``(n_free,)`` for all grids or ``(n_grids, n_free)``.
        fixed_steps: steps of ``"gauss_newton_fixed"``.
        fallback: the optimistix solver (:data:`isp_jax.fitting.SOLVERS`) that re-solves
            the grids ``"chord"`` did not verify (``refitted`` marks them).
    """
    if solver == FIXED_GN:
        max_steps = int(fixed_steps)
        if max_steps < 1:
            raise InputError(f"fixed_steps={fixed_steps!r} must be a positive integer")
    else:
        check_solver(solver, batch=True)
    check_solver(fallback)
    if int(chunk_size) < 1:
        raise InputError(f"chunk_size={chunk_size!r} must be a positive integer")
    treedef, leaves, axes, n = _batch_axes(problem.data, data_stack)
    starts = _theta0_stack(problem, theta0, n)
    settings = (solver, float(rtol), float(atol), int(max_steps), int(chunk_size), fallback)
    if jax.process_count() == 1:
        return _fit_local(problem, treedef, leaves, axes, starts, n, *settings)
    # this process's share: rows lo:lo+per, padded by repeating the last grid
    per = -(-n // jax.process_count())
    first = jax.process_index() * per
    rows = np.minimum(np.arange(first, first + per), n - 1)
    mine = [
        leaf if a is None else np.asarray(leaf)[rows] for leaf, a in zip(leaves, axes, strict=True)
    ]
    local = _fit_local(problem, treedef, mine, axes, starts[rows], per, *settings)
    return _gathered(local, n)


def _gathered(local: BatchFitResult, n: int) -> BatchFitResult:
    """Every process's share of a distributed :func:`fit_batch`, in grid order (rows < n)."""
    from jax.experimental import multihost_utils

    def gather(x):
        return np.asarray(multihost_utils.process_allgather(np.asarray(x), tiled=True))[:n]

    fields = ("value", "stderr", "converged", "iterations", "cost", "residual_variance",
              "condition_number", "identifiable", "refitted")  # fmt: skip
    out = {f: gather(getattr(local, f)) for f in fields}
    result = result_from_index(gather(result_index(local.result)))
    return BatchFitResult(names=local.names, units=local.units, result=result,
                          solver=local.solver, **out)  # fmt: skip


def _fit_local(problem, treedef, leaves, axes, starts, n, solver, rtol, atol, max_steps,
               chunk_size, fallback) -> BatchFitResult:  # fmt: skip
    """:func:`fit_batch` of the grids ``leaves`` on this process's device."""
    # a batch of fewer than SMALL_BATCH grids is padded to that many (its solves cost
    # little), so that small batches of any size reuse one compiled program
    size = min(int(chunk_size), max(n, SMALL_BATCH))
    in_axes = treedef.unflatten(axes)
    n_res = np.shape(problem.mask)[0]
    call = _batched(problem, in_axes, solver, float(rtol), float(atol), int(max_steps))
    cat = _solve_all(call, treedef, leaves, axes, starts, n, size, n_res)
    refitted = np.zeros(n, dtype=bool)
    if solver == CHORD:
        refitted = ~succeeded(cat["result"])
        if refitted.any():
            again = _batched(problem, in_axes, fallback, float(rtol), float(atol), int(max_steps))
            small = min(size, FALLBACK_CHUNK)
            cat = _refit(cat, refitted, again, treedef, leaves, axes, starts, small, n_res)
    return _collect(cat, problem, solver, refitted)
