"""Staged forward selection stopped by a false-discovery-rate rule (``--terms fdr``).

A TPOINT term list, chosen the way TPOINT's own automatic modelling opens the harmonics:
stage 0 offers the mount's standard terms, stage k the harmonics whose highest multiple is
k (single-factor and two-factor, :func:`isp_jax.selection.selection.candidate_terms`), and
each stage's candidates stay on offer in the later stages. Within a stage the candidate
whose addition lowers the residual sum of squares most is added while its partial F-test
passes the Benjamini-Gavrilov threshold; when it fails, the next stage is opened.

**The stopping rule** (Benjamini & Gavrilov 2009, *Ann. Appl. Stat.* 3, 179: "A simple
forward selection procedure based on false discovery rate control"): the i-th addition is
kept when its p-value is at most ``alpha_i = q i / (m + 1 - i (1 - q))``, with ``m`` the
number of candidates opened so far (the stages' candidates up to the current one: a
stage is a new family of hypotheses, as the staged search offers them) and ``q``
(default 0.1) the false-discovery rate. The p-value is the
partial F-test of the added column, ``F = (RSS_old - RSS_new) / (RSS_new / (N - k))`` on
(1, N - k) degrees of freedom (N residuals, k terms after the addition). Selection stops
at a third of the residuals' count in terms, like the stepwise search.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.selection.sky_model import harmonic_orders

__all__ = ["FdrSelection", "fdr_select", "bg_threshold", "stages", "DEFAULT_Q"]

#: the false-discovery rate of the stopping rule
DEFAULT_Q = 0.1


@dataclass(frozen=True)
class FdrSelection:
    """The chosen terms (base first, then in order of addition) and each addition's
    ``{"term", "stage", "p_value", "threshold", "rss"}``."""

    names: tuple[str, ...]
    path: list[dict]
    q: float
    n_candidates: int


def bg_threshold(i: int, m: int, q: float = DEFAULT_Q) -> float:
    """Benjamini-Gavrilov's threshold of the i-th addition among ``m`` candidates."""
    return q * i / (m + 1 - i * (1 - q))


def stages(pool: Sequence[str], mount: str = "altaz") -> list[list[str]]:
    """The candidates by stage: standard terms, then harmonics by highest multiple."""
    harmonic = [c for c in pool if harmonic_term(c, mount) is not None]
    top = {c: int(max(o)) for c, o in zip(harmonic, harmonic_orders(harmonic), strict=True)}
    out = [[c for c in pool if c not in top]]
    for k in range(1, max(top.values(), default=0) + 1):
        out.append([c for c in harmonic if top[c] == k])
    return out


def _rss_and_basis(matrix, target):
    q, r = np.linalg.qr(matrix)
    residual = target - q @ (q.T @ target)
    return float(residual @ residual), q, residual


def fdr_select(columns: dict, target: np.ndarray, base: Sequence[str], staged: list[list[str]],
               *, q: float = DEFAULT_Q, max_terms: int | None = None) -> FdrSelection:  # fmt: skip
    """Staged forward selection with the Benjamini-Gavrilov stop (module docstring).

    ``columns`` maps every name to its column, ``staged`` the candidates by stage.
    """
    from scipy.stats import f as f_dist

    names = list(base)
    cap = max_terms or max(len(base) + 1, target.size // 3)
    n_res = target.size
    rss, basis, residual = _rss_and_basis(np.stack([columns[c] for c in names], 1), target)
    path, pool = [], []
    for stage, opened in enumerate(staged):
        pool += [c for c in opened if c not in names]
        while pool and len(names) < cap:
            cand = np.stack([columns[c] for c in pool], axis=1)
            u = cand - basis @ (basis.T @ cand)
            size = np.linalg.norm(u, axis=0)
            ok = size > 1e-9 * np.maximum(np.linalg.norm(cand, axis=0), 1.0)
            gain = np.where(ok, (u.T @ residual) ** 2 / np.where(ok, size**2, 1.0), -1.0)
            k = int(np.argmax(gain))
            if gain[k] <= 0:
                break
            dof = n_res - len(names) - 1
            new_rss = rss - gain[k]
            p_value = float(f_dist.sf(gain[k] / (new_rss / dof), 1, dof)) if dof > 0 else 1.0
            opened = len(pool) + len(names) - len(base)  # the candidates offered so far
            threshold = bg_threshold(len(names) - len(base) + 1, opened, q)
            if p_value > threshold:
                break
            names.append(pool.pop(k))
            rss, basis, residual = _rss_and_basis(np.stack([columns[c] for c in names], 1), target)
            path.append({"term": names[-1], "stage": stage, "p_value": p_value,
                         "threshold": threshold, "rss": rss})  # fmt: skip
    return FdrSelection(tuple(names), path, q, sum(len(s) for s in staged))
