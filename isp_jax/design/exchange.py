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

With a prior (``draw_rows``, the candidates' rows at the prior's draws), the D and A
criteria are averaged over the draws and each swap is evaluated for every draw at once
by rank updates (:mod:`isp_jax.design.bayesian`); ``info`` is then the mean information,
on which the starts (and E and G) work.

A start that is singular is replaced by a greedy forward selection (the
candidate that most improves a slightly regularised criterion, one at a time:
the sequential construction of Wynn and Mitchell's DETMAX).
"""

from __future__ import annotations

import numpy as np

from isp_jax.design import bayesian, criteria

__all__ = ["Candidates", "exchange", "greedy_start", "random_start"]

#: a swap must improve the criterion by this relative amount (ends cycling on ties)
IMPROVE_RTOL = 1e-10
#: swaps evaluated exactly per design point by the G criterion (see :func:`_value`)
G_SCREEN = 48


class Candidates:
    """A candidate set: poses (rad), their information ``F`` and pairwise distances (deg).

    ``draw_rows`` (``(S, K, c, p)``), ``draw_info`` (``(S, K, p, p)``) and ``given_draws``
    (``(S, p, p)``) are set for a prior: the rows, their information and the given
    poses' information at each of its draws.
    """

    draw_rows = None
    draw_info = None
    given_draws = None

    def __init__(self, first, second, rows, *, given_first=(), given_second=(), given_rows=None):
        self.first = np.asarray(first, dtype=np.float64)
        self.second = np.asarray(second, dtype=np.float64)
        self.rows = np.asarray(rows, dtype=np.float64)
        self.info = np.einsum("kcp,kcq->kpq", self.rows, self.rows)
        p = self.rows.shape[-1]
        given = np.zeros((0, *self.rows.shape[1:])) if given_rows is None else given_rows
        self.given_info = np.einsum("kcp,kcq->pq", given, given) if len(given) else np.zeros((p, p))
        pts = np.degrees(np.stack([self.first, self.second], axis=1))
        self.distance = _distance(pts, pts)
        gpts = np.degrees(np.stack([np.asarray(given_first), np.asarray(given_second)], axis=1))
        far = _distance(pts, gpts.reshape(-1, 2))
        self.given_gap = far.min(axis=1) if far.size else np.full(len(pts), np.inf)

    def __len__(self) -> int:
        return int(self.first.shape[0])

    def allowed(self, design: np.ndarray, skip: int | None, min_spacing: float) -> np.ndarray:
        """Boolean ``(K,)``: candidates that may join ``design`` (minus position ``skip``)."""
        others = np.delete(design, skip) if skip is not None else design
        ok = np.ones(len(self), dtype=bool)
        ok[others] = False
        if skip is not None:
            ok[design[skip]] = True
        if min_spacing > 0:
            ok &= self.given_gap >= min_spacing
            if others.size:
                ok &= self.distance[:, others].min(axis=1) >= min_spacing
        return ok


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance in degrees, the azimuth-like difference wrapped to ±180°."""
    d = a[:, None, :] - b[None, :, :]
    d[..., 0] = (d[..., 0] + 180.0) % 360.0 - 180.0
    return np.sqrt(np.sum(d**2, axis=-1))


def _value(name, info, sens, ok=None):
    """The criterion of each matrix of ``info`` (``inf`` where not ``ok``).

    G is costly (every envelope pose for every swap): it is evaluated only on the
    ``G_SCREEN`` allowed swaps that are best by D (Kiefer and Wolfowitz's equivalence
    theorem makes D- and G-optimal approximate designs coincide, so D ranks G's
    contenders well), the others count as ``inf``.
    """
    ok = np.ones(info.shape[:-2], dtype=bool) if ok is None else ok
    if name != "G" or info.ndim < 3 or info.shape[0] <= G_SCREEN:
        return np.where(ok, criteria.values(name, info, sens), np.inf)
    d = np.where(ok, criteria.values("D", info), np.inf)
    top = np.argsort(d)[:G_SCREEN]
    top = top[np.isfinite(d[top])]
    out = np.full(info.shape[0], np.inf)
    out[top] = criteria.values("G", info[top], sens)
    return out


def greedy_start(cand: Candidates, n: int, name: str, sens, min_spacing: float, rng) -> np.ndarray:
    """``n`` candidates chosen one at a time, each the best for a regularised criterion."""
    p = cand.info.shape[-1]
    ridge = 1e-6 * np.trace(cand.info.mean(axis=0)) / p * np.eye(p)
    design = np.array([], dtype=np.int64)
    info = cand.given_info + ridge
    for _ in range(n):
        ok = cand.allowed(design, None, min_spacing)
        if not np.any(ok):
            break
        vals = _value(name, info + cand.info, sens, ok)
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
    name: str,
    sens=None,
    *,
    min_spacing: float = 0.0,
    max_passes: int = 100,
):
    """Improve the design ``start`` (candidate indices) by exchange; see the module docstring.

    Returns ``(design, value, history)``: the indices, the criterion value (averaged over
    the prior's draws, for D and A with a prior) and the value after each pass
    (non-increasing).
    """
    design = np.asarray(start, dtype=np.int64).copy()
    if cand.draw_rows is not None and name in bayesian.NAMES:
        state = bayesian.DrawState(name, cand.draw_rows, cand.given_draws, design,
                                   cand.draw_info)  # fmt: skip
        if not np.isfinite(state.value):  # singular at a draw: first the mean information's
            design = _exchange(cand, design, name, sens, min_spacing, max_passes)[0]
        return _exchange_draws(cand, design, name, min_spacing, max_passes)
    return _exchange(cand, design, name, sens, min_spacing, max_passes)


def _exchange(cand, design, name, sens, min_spacing, max_passes):
    info = cand.given_info + cand.info[design].sum(axis=0)
    value = float(_value(name, info, sens))
    history = [value]
    for _ in range(max_passes):
        changed = False
        for i in range(len(design)):
            without = info - cand.info[design[i]]
            vals = _value(name, without + cand.info, sens, cand.allowed(design, i, min_spacing))
            k = int(np.argmin(vals))
            better = vals[k] < value - IMPROVE_RTOL * abs(value) if np.isfinite(value) else True
            if k != design[i] and np.isfinite(vals[k]) and better:
                design[i], info, value, changed = k, without + cand.info[k], float(vals[k]), True
        history.append(value)
        if not changed:
            break
    return design, value, history


def _exchange_draws(cand, design, name, min_spacing, max_passes):
    """The exchange on the criterion averaged over the prior's draws; each accepted swap
    is re-evaluated exactly (:func:`isp_jax.design.bayesian.objective`) before it is kept."""
    state = bayesian.DrawState(name, cand.draw_rows, cand.given_draws, design, cand.draw_info)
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
    return state.design, state.value, history
