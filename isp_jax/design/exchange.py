"""Exchange over a candidate set: the modified Fedorov algorithm, with a greedy start.

Each candidate pose ``k`` contributes ``F_k = J_kᵀ J_k`` to the information
matrix (its whitened Jacobian rows ``J_k``, :mod:`isp_jax.design.model`), so a
design of ``N`` candidates has ``M = M_given + Σ F_k``. The modified Fedorov
exchange (Cook and Nachtsheim, "A comparison of algorithms for constructing
exact D-optimal designs", Technometrics 22, 1980; Atkinson, Donev and Tobias,
*Optimum Experimental Designs, with SAS*, OUP 2007, ch. 12) visits each design
point in turn, swaps it for the candidate that most improves the criterion
(:mod:`isp_jax.design.criteria`), and repeats until a full pass changes nothing.
A swap is accepted only when it improves the criterion, so the criterion never
worsens. Every candidate is used at most once (the written grid has no
duplicate poses), and a candidate closer than ``min_spacing`` (degrees, in the
plane of the two envelope commands) to another design or given pose is not allowed.

With a prior (``draws``, the candidates' rows at the prior's draws), a criterion
``averaged_over_prior`` (D, A) is averaged over the draws and each swap is evaluated for
every draw at once by rank updates (:mod:`isp_jax.design.bayesian`); ``info`` is then the
mean information, on which the starts (and E and G) work. The candidates are those of
:mod:`isp_jax.design.candidates`.

A start that is singular is replaced by a greedy forward selection (the
candidate that most improves a slightly regularised criterion, one at a time:
the sequential construction of Wynn and Mitchell's DETMAX).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from isp_jax.design import bayesian
from isp_jax.design.candidates import Candidates
from isp_jax.design.criteria import Criterion

__all__ = ["Exchanged", "exchange", "greedy_start", "random_start"]

#: a swap must improve the criterion by this relative amount (ends cycling on ties)
IMPROVE_RTOL = 1e-10
#: swaps evaluated exactly per design point by a screened criterion (see :func:`_value`)
SCREENED = 48


class Exchanged(NamedTuple):
    """An exchanged design: its candidate indices, its criterion value (averaged over the
    prior's draws, for a criterion ``averaged_over_prior`` with a prior) and the value after
    each pass (non-increasing)."""

    design: np.ndarray
    value: float
    history: list


def _value(criterion: Criterion, info, sens, ok=None):
    """The criterion of each matrix of ``info`` (``inf`` where not ``ok``).

    A criterion with a ``screen`` (G: every envelope pose for every swap) is evaluated
    only on the ``SCREENED`` allowed swaps that are best by its screen (D), the others
    count as ``inf``.
    """
    ok = np.ones(info.shape[:-2], dtype=bool) if ok is None else ok
    screen = criterion.screen
    if screen is None or info.ndim < 3 or info.shape[0] <= SCREENED:
        return np.where(ok, criterion.values(info, sens), np.inf)
    d = np.where(ok, screen.values(info, sens), np.inf)
    top = np.argsort(d)[:SCREENED]
    top = top[np.isfinite(d[top])]
    out = np.full(info.shape[0], np.inf)
    out[top] = criterion.values(info[top], sens)
    return out


def greedy_start(cand: Candidates, n: int, criterion: Criterion, sens, min_spacing: float,
                 rng) -> np.ndarray:  # fmt: skip
    """``n`` candidates chosen one at a time, each the best for a regularised criterion."""
    p = cand.info.shape[-1]
    ridge = 1e-6 * np.trace(cand.info.mean(axis=0)) / p * np.eye(p)
    design = np.array([], dtype=np.int64)
    info = cand.given_info + ridge
    for _ in range(n):
        ok = cand.allowed(design, None, min_spacing)
        if not np.any(ok):
            break
        vals = _value(criterion, info + cand.info, sens, ok)
        best = np.flatnonzero(vals == vals.min())
        k = (
            int(rng.choice(best))
            if np.isfinite(vals.min())
            else int(rng.choice(np.flatnonzero(ok)))
        )
        design = np.append(design, k)
        info = info + cand.info[k]
    return design


def random_start(cand: Candidates, n: int, min_spacing: float, rng) -> np.ndarray:
    """``n`` distinct candidates drawn at random, respecting ``min_spacing`` where possible."""
    design = np.array([], dtype=np.int64)
    for k in rng.permutation(len(cand)):
        if len(design) == n:
            break
        if cand.allowed(design, None, min_spacing)[k]:
            design = np.append(design, k)
    return design


def exchange(
    cand: Candidates,
    start,
    criterion: Criterion,
    sens=None,
    *,
    min_spacing: float = 0.0,
    max_passes: int = 100,
) -> Exchanged:
    """Improve the design ``start`` (candidate indices) by exchange; see the module docstring.

    Returns the :class:`Exchanged` design ``(design, value, history)``.
    """
    design = np.asarray(start, dtype=np.int64).copy()
    if cand.draws is not None and criterion.averaged_over_prior:
        state = bayesian.DrawState(criterion, cand.draws, design)
        if not np.isfinite(state.value):  # singular at a draw: first the mean information's
            design = _exchange(cand, design, criterion, sens, min_spacing, max_passes)[0]
        return _exchange_draws(cand, design, criterion, min_spacing, max_passes)
    return _exchange(cand, design, criterion, sens, min_spacing, max_passes)


def _exchange(cand, design, criterion, sens, min_spacing, max_passes):
    info = cand.given_info + cand.info[design].sum(axis=0)
    value = float(_value(criterion, info, sens))
    history = [value]
    for _ in range(max_passes):
        changed = False
        for i in range(len(design)):
            without = info - cand.info[design[i]]
            ok = cand.allowed(design, i, min_spacing)
            vals = _value(criterion, without + cand.info, sens, ok)
            k = int(np.argmin(vals))
            better = vals[k] < value - IMPROVE_RTOL * abs(value) if np.isfinite(value) else True
            if k != design[i] and np.isfinite(vals[k]) and better:
                design[i], info, value, changed = k, without + cand.info[k], float(vals[k]), True
        history.append(value)
        if not changed:
            break
    return Exchanged(design, value, history)


def _exchange_draws(cand, design, criterion, min_spacing, max_passes):
    """The exchange on the criterion averaged over the prior's draws; each accepted swap
    is re-evaluated exactly (:func:`isp_jax.design.bayesian.objective`) before it is kept."""
    state = bayesian.DrawState(criterion, cand.draws, design)
    history = [state.value]
    for _ in range(max_passes):
        changed = False
        for i in range(len(design)):
            if not np.isfinite(state.value):
                break
            vals = state.swaps(i, cand.allowed(state.design, i, min_spacing))
            k = int(np.argmin(vals))
            bar = state.value - IMPROVE_RTOL * abs(state.value)
            if k == state.design[i] or not (vals[k] < bar):
                continue
            kept = state.design.copy()
            trial = kept.copy()
            trial[i] = k
            state.set(trial)
            if state.value < bar:
                changed = True
            else:  # the update's rounding: not better when evaluated exactly
                state.set(kept)
        history.append(state.value)
        if not changed:
            break
    return Exchanged(state.design, state.value, history)
