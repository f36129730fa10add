"""The search for the best design of ``n`` poses in a :class:`~isp_jax.design.setting.Setting`.

Exchange (:mod:`isp_jax.design.exchange`) from ``restarts`` starts (one greedy, the rest
random), then the continuous refinement of all the exchanged designs at once
(:mod:`isp_jax.design.refine`); a refined design is kept only when it is feasible (every
pose visible, the spacing kept, no two poses closer than :data:`DISTINCT_DEG`) and its
exact criterion is better than the exchange's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax._progress import progress
from isp_jax.design.criteria import Criterion
from isp_jax.design.exchange import Exchanged, exchange, greedy_start, random_start
from isp_jax.design.model import DesignModel
from isp_jax.design.refine import refine
from isp_jax.design.setting import Setting
from isp_jax.errors import InputError

__all__ = ["Searched", "search", "exchanged", "DISTINCT_DEG", "JITTER_RAD"]

#: two poses closer than this (deg) are one pose (the grid reader rejects duplicates)
DISTINCT_DEG = 1e-3
#: the spread of the moves applied to the refinement's restarts after the first (rad)
JITTER_RAD = np.deg2rad(0.5)


@dataclass(frozen=True, eq=False)
class Searched:
    """The best design found: its poses ``(n, 2)`` (rad), the criterion after the exchange
    (before the refinement), whether the refinement improved on it, and the exchange's
    value after each pass."""

    poses: np.ndarray
    exchange_value: float
    refined: bool
    history: list


def _feasible(dm: DesignModel, x: np.ndarray, given: np.ndarray, min_spacing: float) -> bool:
    if not np.all(dm.visible(x[:, 0], x[:, 1])):
        return False
    pts = np.degrees(np.concatenate([given, x]))
    d = pts[:, None, :] - pts[None, :, :]
    d[..., 0] = (d[..., 0] + 180.0) % 360.0 - 180.0
    dist = np.sqrt(np.sum(d**2, axis=-1))[len(given) :, :]
    np.fill_diagonal(dist[:, len(given) :], np.inf)
    return bool(dist.min(initial=np.inf) >= max(min_spacing, DISTINCT_DEG))


def exchanged(cand, n: int, criterion: Criterion, sens, min_spacing: float, restarts: int, rng,
              bar) -> list[Exchanged]:  # fmt: skip
    """The exchanged design of each start (the first greedy, the others random; a random
    start that is singular is replaced by a greedy one)."""
    designs = []
    for r in range(restarts):
        start = greedy_start(cand, n, criterion, sens, min_spacing, rng) if r == 0 else None
        if start is None:
            start = random_start(cand, n, min_spacing, rng)
            if not np.isfinite(criterion.values(cand.given_info + cand.info[start].sum(0), sens)):
                start = greedy_start(cand, n, criterion, sens, min_spacing, rng)
        if len(start) < n:
            raise InputError(
                f"only {len(start)} candidate poses are at least the minimum spacing apart; "
                f"lower --min-spacing or --n-poses ({n})"
            )
        designs.append(exchange(cand, start, criterion, sens, min_spacing=min_spacing))
        bar.update()
    return designs


def search(setting: Setting, n: int, criterion: Criterion, sens, *, min_spacing: float,
           restarts: int, rng, refine_steps: int) -> Searched:  # fmt: skip
    """The best design of ``n`` poses (module docstring)."""
    dm, cand, given = setting.dm, setting.candidates, setting.given.poses
    stages = restarts + (refine_steps > 0)
    bar = progress(total=stages, desc=f"design of {n} poses", unit="stage")
    designs = exchanged(cand, n, criterion, sens, min_spacing, restarts, rng, bar)
    best = designs[int(np.argmin([d.value for d in designs]))]
    best_x = cand.poses[best.design]
    best_value, refined = best.value, False
    if refine_steps > 0:
        starts = np.stack([cand.poses[d.design] for d in designs])
        # restarts that exchanged to the same design start from a slightly moved copy
        jitter = rng.normal(0.0, JITTER_RAD, starts.shape)
        jitter[0] = 0.0
        starts = starts + jitter
        lo, hi = setting.envelope.lo_rad, setting.envelope.hi_rad
        for x in refine(
            dm,
            criterion,
            starts,
            cand.given_info,
            given,
            sens,
            lo,
            hi,
            # distinct poses at least: an optimal plan pulls poses onto the same point,
            # which the exact check below refuses (it kept no refinement at spacing 0)
            min_spacing=max(min_spacing, 10 * DISTINCT_DEG),
            steps=refine_steps,
        ):
            rows = dm.numpy_rows(x[:, 0], x[:, 1])
            info = cand.given_info + np.einsum("kcp,kcq->pq", rows, rows)
            value = float(criterion.values(info, sens))
            if value < best_value and _feasible(dm, x, given, min_spacing):
                best_x, best_value, refined = x, value, True
        bar.update()  # the refinement: one compiled program over every start
    bar.close()
    return Searched(best_x, best.value, refined, best.history)
