"""The criterion averaged over a prior (Bayesian design): its value, and its swaps by rank updates.

With a prior on the error terms ``θ``, each candidate pose ``k`` has whitened rows
``R_k(θ)`` (``(c, p)``, ``c`` readout channels) and information ``F_k(θ) = R_kᵀ R_k``.
A design's information at one truth is ``M(θ) = M_given(θ) + Σ F_k(θ)``, and the
Bayesian criterion is the criterion averaged over the prior (Chaloner and Verdinelli,
"Bayesian experimental design: a review", Statist. Sci. 10, 1995, sec. 2.2), estimated
on a fixed set of ``S`` draws ``θ_1 .. θ_S``:

    ``Φ = (1/S) Σ_s φ(M(θ_s))``,   ``φ`` = D (``-log det M / p``) or A (``trace M⁻¹``).

:func:`objective` is that mean, each draw by the rule of :mod:`isp_jax.design.criteria`
(``inf`` when any draw is not identifiable). The exchange swaps one pose ``o`` for a
candidate ``k`` at every draw at once: ``M' = M + Vᵀ S V`` with ``V = [R_k; R_o]``
(``(2c, p)``) and ``S = diag(1_c, -1_c)``, so with ``Q = V M⁻¹ Vᵀ`` and ``T = S + Q``

- ``det M' = det M · det(I + S Q)`` (the matrix determinant lemma);
- ``trace M'⁻¹ = trace M⁻¹ - trace(T⁻¹ V M⁻² Vᵀ)`` (Woodbury),

``2c x 2c`` matrices for all draws and candidates (:meth:`DrawState.swaps`), never a
``p x p`` factorisation per swap. A swap the exchange accepts is checked by
:func:`objective` on the new design before it is kept.
"""

from __future__ import annotations

import numpy as np

from isp_jax.design import criteria

__all__ = ["NAMES", "objective", "DrawState"]

#: criteria whose prior average the exchange optimises by rank updates
NAMES = ("D", "A")
#: a swap whose ``det M' / det M`` (any draw) is below this is singular there
_RATIO_FLOOR = 1e-12


def objective(name: str, info_draws, sens=None) -> float:
    """``(1/S) Σ_s criterion(M_s)`` of the information at each draw ``(S, p, p)``."""
    vals = criteria.values(name, np.asarray(info_draws, dtype=np.float64), sens)
    return float(np.mean(vals)) if np.all(np.isfinite(vals)) else float("inf")


class DrawState:
    """A design's information ``M_s`` at every draw, with ``M_s⁻¹`` for the swaps.

    ``rows`` are the candidates' whitened rows at every draw ``(S, K, c, p)``,
    ``given`` the given poses' information at every draw ``(S, p, p)``.
    """

    def __init__(self, name: str, rows, given, design):
        self.name = name
        self.rows = np.asarray(rows, dtype=np.float64)
        self.info = np.einsum("skcp,skcq->skpq", self.rows, self.rows)
        self.given = np.asarray(given, dtype=np.float64)
        self.set(np.asarray(design, dtype=np.int64))

    def set(self, design) -> None:
        """Make ``design`` (candidate indices) the current design."""
        self.design = np.asarray(design, dtype=np.int64).copy()
        self.m = self.given + self.info[:, self.design].sum(axis=1)
        self.value = objective(self.name, self.m)
        if np.isfinite(self.value):
            self.inv = np.linalg.inv(self.m)
            self.logdet = np.linalg.slogdet(self.m)[1]

    def swaps(self, position: int, ok) -> np.ndarray:
        """``Φ`` after replacing the pose at ``position`` by each candidate ``(K,)``
        (``inf`` where not ``ok`` or singular at a draw; module docstring)."""
        s_count, k_count, c, p = self.rows.shape
        r_in = self.rows  # (S, K, c, p)
        r_out = self.rows[:, self.design[position]]  # (S, c, p)
        u_in = np.einsum("skcp,spq->skcq", r_in, self.inv)
        u_out = np.einsum("scp,spq->scq", r_out, self.inv)
        q = np.empty((s_count, k_count, 2 * c, 2 * c))
        q[:, :, :c, :c] = np.einsum("skcq,skdq->skcd", u_in, r_in)
        q[:, :, :c, c:] = np.einsum("skcq,sdq->skcd", u_in, r_out)
        q[:, :, c:, :c] = np.swapaxes(q[:, :, :c, c:], -1, -2)
        q[:, :, c:, c:] = np.einsum("scq,sdq->scd", u_out, r_out)[:, None]
        sign = np.concatenate([np.ones(c), -np.ones(c)])
        ratio = np.linalg.det(np.eye(2 * c) + sign[:, None] * q)  # det(I + S Q)
        singular = np.any(ratio <= _RATIO_FLOOR, axis=0)
        if self.name == "D":
            with np.errstate(invalid="ignore", divide="ignore"):
                vals = -(self.logdet[:, None] + np.log(ratio)) / p
        else:
            t = q + np.diag(sign)
            # V M⁻² Vᵀ = (V M⁻¹)(V M⁻¹)ᵀ
            w = np.concatenate([u_in, np.broadcast_to(u_out[:, None], u_in.shape)], axis=2)
            pm = np.einsum("skaq,skbq->skab", w, w)
            t = np.where(singular[None, :, None, None], np.eye(2 * c), t)
            drop = np.trace(np.linalg.solve(t, pm), axis1=-2, axis2=-1)
            vals = np.trace(self.inv, axis1=-2, axis2=-1)[:, None] - drop
        out = np.mean(vals, axis=0)
        return np.where(np.asarray(ok) & ~singular & np.isfinite(out), out, np.inf)
