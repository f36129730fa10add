"""The candidate poses of a design: where they lie, what each tells, and how far apart.

The candidates (:func:`candidate_poses`) are a fine grid over the envelope
(:mod:`isp_jax.design.model`), cut to the poses an autocollimator can read (a mirror
target) and, with :class:`isp_jax.design.robust.Constraints`, to the lattice of a
resolution and the poses that stay measurable; at most :data:`MAX_CANDIDATES` of them,
a farthest-point subset. :class:`Candidates` holds them with each one's information
``F_k = J_kᵀ J_k`` (its whitened Jacobian rows ``J_k``) and the distances the minimum
spacing is judged by; with a prior, also their rows at the prior's draws
(:class:`isp_jax.design.bayesian.PriorDraws`). The exchange
(:mod:`isp_jax.design.exchange`) chooses among them; :func:`uniform_poses` spreads a
baseline over them and :func:`choose_check_poses` adds the poses farthest from a plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from isp_jax.design import robust
from isp_jax.design.bayesian import PriorDraws
from isp_jax.design.model import DesignModel, Envelope
from isp_jax.errors import InputError

__all__ = ["Candidates", "candidate_poses", "farthest_points", "uniform_poses",
           "choose_check_poses", "CANDIDATE_STEPS", "MAX_CANDIDATES"]  # fmt: skip

#: candidate grid points per axis (over the envelope, then over its visible part)
CANDIDATE_STEPS = 73
#: at most this many candidates (a farthest-point subset of a denser set)
MAX_CANDIDATES = 1200


@dataclass(frozen=True, eq=False)
class Candidates:
    """A candidate set: poses (rad), their information and distances (deg), the given poses'.

    Attributes:
        first, second: the candidates' envelope commands (rad), ``(K,)``.
        rows: their whitened rows at zero errors, ``(K, c, p)``.
        info: each one's information ``F_k`` ``(K, p, p)``: with a prior, its mean over
            the prior's draws (what the starts, E and G work on).
        given_info: the given poses' information ``(p, p)`` (likewise).
        distance: between candidates, degrees ``(K, K)``.
        given_gap: from each candidate to the nearest given pose, degrees ``(K,)``.
        draws: the rows at the prior's draws (:class:`PriorDraws`), or None.
    """

    first: np.ndarray
    second: np.ndarray
    rows: np.ndarray
    info: np.ndarray
    given_info: np.ndarray
    distance: np.ndarray
    given_gap: np.ndarray
    draws: PriorDraws | None = None

    @classmethod
    def of(cls, first, second, rows, *, given_first=(), given_second=(),
           given_rows=None) -> Candidates:  # fmt: skip
        """The candidates of poses ``first, second`` with whitened rows ``rows``, beside the
        given poses (their commands and rows ``(n, c, p)``, or None)."""
        first = np.asarray(first, dtype=np.float64)
        second = np.asarray(second, dtype=np.float64)
        rows = np.asarray(rows, dtype=np.float64)
        p = rows.shape[-1]
        given = np.zeros((0, *rows.shape[1:])) if given_rows is None else given_rows
        given_info = np.einsum("kcp,kcq->pq", given, given) if len(given) else np.zeros((p, p))
        pts = np.degrees(np.stack([first, second], axis=1))
        gpts = np.degrees(np.stack([np.asarray(given_first), np.asarray(given_second)], axis=1))
        far = _distance(pts, gpts.reshape(-1, 2))
        return cls(first, second, rows, np.einsum("kcp,kcq->kpq", rows, rows), given_info,
                   _distance(pts, pts),
                   far.min(axis=1) if far.size else np.full(len(pts), np.inf))  # fmt: skip

    def with_prior(self, draws: PriorDraws) -> Candidates:
        """These candidates with the prior's draws, and the information averaged over them."""
        info = np.einsum("skcp,skcq->kpq", draws.rows, draws.rows) / draws.rows.shape[0]
        return replace(self, info=info, given_info=draws.given.mean(axis=0), draws=draws)

    def __len__(self) -> int:
        return int(self.first.shape[0])

    @property
    def poses(self) -> np.ndarray:
        """``(K, 2)``: the candidates' envelope commands (rad)."""
        return np.stack([self.first, self.second], axis=1)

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

    def indices(self, first, second) -> np.ndarray:
        """The candidate index of each pose (a design's poses are candidates)."""
        gap = np.abs(self.first[None, :] - np.asarray(first)[:, None])
        gap += np.abs(self.second[None, :] - np.asarray(second)[:, None])
        return np.argmin(gap, axis=1)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance in degrees, the azimuth-like difference wrapped to ±180°."""
    d = a[:, None, :] - b[None, :, :]
    d[..., 0] = (d[..., 0] + 180.0) % 360.0 - 180.0
    return np.sqrt(np.sum(d**2, axis=-1))


def mesh(lo, hi, steps: int):
    """A ``steps x steps`` grid over the box ``lo, hi`` (rad), flattened."""
    a, b = (np.linspace(lo[i], hi[i], steps) for i in range(2))
    first, second = np.meshgrid(a, b, indexing="xy")
    return first.ravel(), second.ravel()


def _lattice(env: Envelope, resolution_deg: float):
    axes = [
        np.arange(math.ceil(lo / resolution_deg - 1e-9), math.floor(hi / resolution_deg + 1e-9) + 1)
        * resolution_deg
        for lo, hi in (env.first_deg, env.second_deg)
    ]
    if axes[0].size * axes[1].size > 400_000:
        raise InputError(f"resolution_deg {resolution_deg:g} (the command line's "
                         f"--resolution-deg) gives too many candidate poses "
                         f"over {env.text()}: choose a coarser resolution")  # fmt: skip
    first, second = np.meshgrid(*axes, indexing="xy")
    return np.deg2rad(np.round(first.ravel(), 10)), np.deg2rad(np.round(second.ravel(), 10))


def candidate_poses(dm: DesignModel, env: Envelope, steps: int = CANDIDATE_STEPS,
                    constraints=None):  # fmt: skip
    """The candidate poses ``(first, second)`` (rad): a ``steps x steps`` grid over the
    envelope and, for a mirror, a second one over the bounding box of its visible part;
    with ``constraints`` (:mod:`isp_jax.design.robust`) the lattice of its resolution, cut
    to the poses that meet them, azimuth ``±180°`` counted once."""
    constraints = constraints or robust.Constraints()
    lo, hi = env.lo_rad, env.hi_rad
    first, second = mesh(lo, hi, steps)
    seen = dm.visible(first, second)
    if dm.setup.target == "mirror" and np.any(seen):
        pad = (hi - lo) / (steps - 1)
        lo2 = np.maximum(np.array([first[seen].min(), second[seen].min()]) - pad, lo)
        hi2 = np.minimum(np.array([first[seen].max(), second[seen].max()]) + pad, hi)
        first, second = mesh(lo2, hi2, steps)
        seen = dm.visible(first, second)
    if constraints.resolution_deg is not None:
        first, second = _lattice(env, constraints.resolution_deg)
        seen = dm.visible(first, second)
    keep = np.zeros(first.shape, dtype=bool)
    keep[robust.dedupe_azimuth(first, second)] = True
    seen &= keep
    if np.any(seen):
        seen[seen] = robust.allowed(dm, constraints, first[seen], second[seen])
    if not np.any(seen):
        raise InputError(
            f"no pose of the envelope {env.text()} can be read (the autocollimator sees "
            "readouts within a few degrees, within the joints' ranges, for every error of "
            "the prior): choose a smaller envelope or prior"
        )
    first, second = first[seen], second[seen]
    if first.size > MAX_CANDIDATES:
        keep = np.sort(farthest_points(first, second, MAX_CANDIDATES))
        first, second = first[keep], second[keep]
    return first, second


def farthest_points(first, second, n: int, start: int | None = None) -> np.ndarray:
    """Indices of ``n`` points chosen by farthest-point sampling (a maximin spread)."""
    x, y = np.degrees(np.asarray(first, float)), np.degrees(np.asarray(second, float))
    k = int(np.argmin((x - x.mean()) ** 2 + (y - y.mean()) ** 2)) if start is None else start
    chosen = [k]
    gap = np.sqrt((x - x[k]) ** 2 + (y - y[k]) ** 2)
    d, e = np.empty_like(gap), np.empty_like(gap)
    for _ in range(min(n, x.size) - 1):
        k = int(np.argmax(gap))
        chosen.append(k)
        np.square(np.subtract(x, x[k], out=d), out=d)
        d += np.square(np.subtract(y, y[k], out=e), out=e)
        np.minimum(gap, np.sqrt(d, out=d), out=gap)
    return np.asarray(chosen)


def uniform_poses(cand_first, cand_second, n: int):
    """``n`` poses spread uniformly over the candidate set (farthest-point sampling)."""
    idx = farthest_points(cand_first, cand_second, n)
    return cand_first[idx], cand_second[idx]


def choose_check_poses(cand: Candidates, taken: np.ndarray, k: int) -> np.ndarray:
    """``k`` candidates (rad, ``(k, 2)``), each the farthest (degrees) from every pose taken
    so far: the planned ones, the given ones and the check poses already chosen."""
    if k == 0:
        return np.zeros((0, 2))
    points = np.degrees(np.stack([cand.first, cand.second], axis=1))
    taken = np.degrees(np.asarray(taken, dtype=np.float64).reshape(-1, 2))
    nearest = np.full(len(points), np.inf)
    for pose in taken:
        nearest = np.minimum(nearest, np.hypot(*(points - pose).T))
    chosen = []
    for _ in range(min(k, len(points))):
        i = int(np.argmax(nearest))
        if not nearest[i] > 0:
            break  # every candidate is taken
        chosen.append(i)
        nearest = np.minimum(nearest, np.hypot(*(points - points[i]).T))
    if len(chosen) < k:
        raise InputError(f"{k} check poses asked but only {len(chosen)} candidates are left")
    return np.stack([cand.first[chosen], cand.second[chosen]], axis=1)
