"""The criterion averaged over a prior (Bayesian design): its value, and its swaps by rank updates.

With a prior on the error terms ``θ``, each candidate pose ``k`` has whitened rows
``R_k(θ)`` (``(c, p)``, ``c`` readout channels) and information ``F_k(θ) = R_kᵀ R_k``.
A design's information at one truth is ``M(θ) = M_given(θ) + Σ F_k(θ)``, and the
Bayesian criterion is the criterion averaged over the prior (Chaloner and Verdinelli,
"Bayesian experimental design: a review", Statist. Sci. 10, 1995, sec. 2.2), estimated
on a fixed set of ``S`` draws ``θ_1 .. θ_S``:

    ``Φ = (1/S) Σ_s φ(M(θ_s))``,   ``φ`` a criterion ``averaged_over_prior``:
    D (``-log det M / p``) or A (``trace M⁻¹``).

:func:`objective` is that mean, each draw by the rule of :mod:`isp_jax.design.criteria`
(``inf`` when any draw is not identifiable). The exchange swaps one pose ``o`` for a
candidate ``k`` at every draw at once: ``M' = M + Vᵀ S V`` with ``V = [R_k; R_o]``
(``(2c, p)``) and ``S = diag(1_c, -1_c)``, so with ``Q = V M⁻¹ Vᵀ`` and ``T = S + Q``

- ``det M' = det M · det(I + S Q)`` (the matrix determinant lemma);
- ``trace M'⁻¹ = trace M⁻¹ - trace(T⁻¹ V M⁻² Vᵀ)`` (Woodbury),

``2c x 2c`` matrices for all draws and candidates (:meth:`DrawState.swaps`; the
determinant by its ``c x c`` Schur complement), never a ``p x p`` factorisation per
swap. Where the design without the leaving pose, ``W = M - F_o``, is regular at every draw
(the usual case) the same is done in two steps through ``W⁻¹``, with ``c x c``
matrices only. The criterion reads each swapped design through :class:`Swapped` (its
``of_update``), which forms ``log det M'`` or ``trace M'⁻¹`` only when asked. A swap the
exchange accepts is checked by :func:`objective` on the new design before it is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.design.criteria import Criterion

__all__ = ["PriorDraws", "objective", "information", "DrawState", "Swapped"]

#: a swap whose ``det M' / det M`` (any draw) is below this is singular there
_RATIO_FLOOR = 1e-12
#: below this ``det(M - F_o) / det(M)`` (any draw) a swap is not evaluated through ``M - F_o``
_REST_FLOOR = 1e-6


def objective(criterion: Criterion, info_draws, sens=None) -> float:
    """``(1/S) Σ_s criterion(M_s)`` of the information at each draw ``(S, p, p)``."""
    vals = criterion.values(np.asarray(info_draws, dtype=np.float64), sens)
    return float(np.mean(vals)) if np.all(np.isfinite(vals)) else float("inf")


def information(rows) -> np.ndarray:
    """``F_k = R_kᵀ R_k`` at every draw: ``(S, K, p, p)`` of rows ``(S, K, c, p)``."""
    return np.einsum("skcp,skcq->skpq", rows, rows)


@dataclass(frozen=True)
class PriorDraws:
    """The candidates at the prior's draws: their whitened rows ``(S, K, c, p)``, their
    information ``(S, K, p, p)`` (:func:`information`) and the given poses' information
    ``(S, p, p)``."""

    rows: np.ndarray
    info: np.ndarray
    given: np.ndarray

    @classmethod
    def of(cls, rows, given) -> PriorDraws:
        rows = np.asarray(rows, dtype=np.float64)
        return cls(rows, information(rows), np.asarray(given, dtype=np.float64))


class Swapped:
    """The design's information after each swap ``(S, K)``, as a criterion asks for it
    (:meth:`isp_jax.design.criteria.Criterion.of_update`): ``log_det()`` and
    ``trace_inverse()``, each formed only when asked for."""

    def __init__(self, p: int, log_det, trace_inverse):
        self.p = p
        self._log_det, self._trace_inverse = log_det, trace_inverse

    def log_det(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self._log_det()

    def trace_inverse(self) -> np.ndarray:
        return self._trace_inverse()


class DrawState:
    """A design's information ``M_s`` at every draw, with ``M_s⁻¹`` for the swaps.

    ``draws`` holds the candidates' rows and information and the given poses'
    information at every draw (:class:`PriorDraws`); ``criterion`` is averaged over
    them by rank updates (its ``averaged_over_prior``).
    """

    def __init__(self, criterion: Criterion, draws: PriorDraws, design):
        self.criterion = criterion
        self.rows, self.info, self.given = draws.rows, draws.info, draws.given
        self.set(np.asarray(design, dtype=np.int64))

    def set(self, design) -> None:
        """Make ``design`` (candidate indices) the current design."""
        self.design = np.asarray(design, dtype=np.int64).copy()
        self.m = self.given + self.info[:, self.design].sum(axis=1)
        self.value = objective(self.criterion, self.m)
        self._in = None  # the candidates' products with M⁻¹, made on first use
        if np.isfinite(self.value):
            self.inv = np.linalg.inv(self.m)
            self.logdet = np.linalg.slogdet(self.m)[1]

    def _candidates(self):
        """``R_k M⁻¹`` ``(S, K, c, p)`` and ``R_k M⁻¹ R_kᵀ`` ``(S, K, c, c)``, kept until the
        design changes (the passes of the exchange reuse them while no swap is taken)."""
        if self._in is None:
            s_count, k_count, c, p = self.rows.shape
            flat = self.rows.reshape(s_count, k_count * c, p)
            u = np.matmul(flat, self.inv).reshape(self.rows.shape)
            self._in = u, np.sum(u[:, :, :, None, :] * self.rows[:, :, None, :, :], axis=-1)
        return self._in

    def swaps(self, position: int, ok) -> np.ndarray:
        """``Φ`` after replacing the pose at ``position`` by each candidate ``(K,)``
        (``inf`` where not ``ok`` or singular at a draw; module docstring)."""
        s_count, k_count, c, p = self.rows.shape
        r_out = self.rows[:, self.design[position]]  # (S, c, p)
        u_out = np.matmul(r_out, self.inv)  # (S, c, p), M symmetric
        rest = np.eye(c) - np.matmul(u_out, np.swapaxes(r_out, 1, 2))  # det(W) / det(M)
        if np.min(np.abs(_det(rest))) > _REST_FLOOR:
            return self._swaps_downdated(r_out, u_out, rest, ok)
        u_in, q_in = self._candidates()
        flat_in = u_in.reshape(s_count, k_count * c, p)
        q_io = np.matmul(flat_in, np.swapaxes(r_out, 1, 2)).reshape(s_count, k_count, c, c)
        q_oo = np.matmul(u_out, np.swapaxes(r_out, 1, 2))  # (S, c, c)
        ratio = _swap_ratio(q_in, q_io, q_oo)
        singular = np.any(ratio <= _RATIO_FLOOR, axis=0)

        def trace_inverse():
            sign = np.concatenate([np.ones(c), -np.ones(c)])
            t = np.empty((s_count, k_count, 2 * c, 2 * c))
            t[:, :, :c, :c], t[:, :, :c, c:] = q_in, q_io
            t[:, :, c:, :c], t[:, :, c:, c:] = np.swapaxes(q_io, -1, -2), q_oo[:, None]
            t += np.diag(sign)
            # V M⁻² Vᵀ = (V M⁻¹)(V M⁻¹)ᵀ, blocks: in-in, in-out, out-out
            pm = np.empty_like(t)
            pm[:, :, :c, :c] = np.sum(u_in[:, :, :, None, :] * u_in[:, :, None, :, :], axis=-1)
            cross = np.matmul(flat_in, np.swapaxes(u_out, 1, 2))
            pm[:, :, :c, c:] = cross.reshape(s_count, k_count, c, c)
            pm[:, :, c:, :c] = np.swapaxes(pm[:, :, :c, c:], -1, -2)
            pm[:, :, c:, c:] = np.matmul(u_out, np.swapaxes(u_out, 1, 2))[:, None]
            t = np.where(singular[None, :, None, None], np.eye(2 * c), t)
            drop = np.trace(np.linalg.solve(t, pm), axis1=-2, axis2=-1)
            return np.trace(self.inv, axis1=-2, axis2=-1)[:, None] - drop

        swapped = Swapped(p, lambda: self.logdet[:, None] + np.log(ratio), trace_inverse)
        out = np.mean(self.criterion.of_update(swapped), axis=0)
        return np.where(np.asarray(ok) & ~singular & np.isfinite(out), out, np.inf)

    def _swaps_downdated(self, r_out, u_out, rest, ok) -> np.ndarray:
        """:meth:`swaps` through the design without the leaving pose, ``W = M - F_o``
        (regular at every draw): ``W⁻¹`` by Woodbury, then for each candidate the ``c x c``
        ``I + R_k W⁻¹ R_kᵀ`` (its determinant; for A also ``R_k W⁻² R_kᵀ``)."""
        s_count, k_count, c, p = self.rows.shape
        w_inv = self.inv + np.swapaxes(u_out, 1, 2) @ np.linalg.inv(rest) @ u_out
        w_logdet = self.logdet + np.log(np.abs(_det(rest)))
        flat = self.rows.reshape(s_count, k_count * c, p)
        u = np.matmul(flat, w_inv).reshape(self.rows.shape)
        g = np.eye(c) + np.matmul(u, np.swapaxes(self.rows, -1, -2))  # (S, K, c, c)
        ratio = _det(g)
        singular = np.any(ratio <= _RATIO_FLOOR, axis=0)

        def trace_inverse():
            pm = np.matmul(u, np.swapaxes(u, -1, -2))  # R_k W⁻² R_kᵀ
            safe = np.where(singular[None, :, None, None], np.eye(c), g)
            drop = np.sum(_inv(safe) * np.swapaxes(pm, -1, -2), axis=(-2, -1))
            return np.trace(w_inv, axis1=-2, axis2=-1)[:, None] - drop

        swapped = Swapped(p, lambda: w_logdet[:, None] + np.log(ratio), trace_inverse)
        out = np.mean(self.criterion.of_update(swapped), axis=0)
        return np.where(np.asarray(ok) & ~singular & np.isfinite(out), out, np.inf)


def _inv(a):
    """Inverses of ``(..., c, c)`` matrices (2 x 2 written out)."""
    if a.shape[-1] != 2:
        return np.linalg.inv(a)
    out = np.empty_like(a)
    out[..., 0, 0], out[..., 1, 1] = a[..., 1, 1], a[..., 0, 0]
    out[..., 0, 1], out[..., 1, 0] = -a[..., 0, 1], -a[..., 1, 0]
    return out / _det(a)[..., None, None]


def _det(a):
    """Determinants of ``(..., c, c)`` matrices (2 x 2 written out)."""
    if a.shape[-1] == 2:
        return a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    return np.linalg.det(a)


def _swap_ratio(q_in, q_io, q_oo):
    """``det(I + S Q)`` ``(S, K)`` by blocks: with ``I + S Q = [[I + Q_ii, Q_io],
    [-Q_oi, I - Q_oo]]``, ``det = det(I - Q_oo) det(I + Q_ii + Q_io (I - Q_oo)⁻¹ Q_oi)``
    (a Schur complement); the full ``2c x 2c`` determinant where ``I - Q_oo`` is singular
    (the design without the pose leaving is)."""
    c = q_oo.shape[-1]
    eye = np.eye(c)
    rest = eye - q_oo  # (S, c, c): the same for every candidate
    d_rest = _det(rest)
    q_oi = np.swapaxes(q_io, -1, -2)
    if np.min(np.abs(d_rest)) <= 1e-8:
        top = np.concatenate([eye + q_in, q_io], axis=-1)
        bottom = np.concatenate([-q_oi, np.broadcast_to(rest[:, None], q_in.shape)], axis=-1)
        return np.linalg.det(np.concatenate([top, bottom], axis=-2))
    schur = eye + q_in + q_io @ np.linalg.inv(rest)[:, None] @ q_oi
    return d_rest[:, None] * _det(schur)
