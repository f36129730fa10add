"""What a pose set will deliver: its predicted standard errors, criterion and observability.

:func:`evaluate` applies the one rule :func:`isp_jax.information.covariance.uncertainty`
(``s² = 1``, σ the readout noise) to the whitened rows of the poses (given poses
included); :func:`baselines` evaluates, in the same envelope, the paper's 63 poses
(``paper_grid``, when they lie in it) and ``N`` poses spread uniformly over the
candidates (``uniform``: farthest-point sampling, a maximin design).
"""

from __future__ import annotations

import numpy as np

from isp_jax.data import paper_poses
from isp_jax.design.candidates import Candidates, farthest_points, uniform_poses
from isp_jax.design.criteria import Criterion, GOptimal, get_criterion, observability
from isp_jax.design.model import DesignModel, Envelope
from isp_jax.design.result import Evaluation
from isp_jax.information.covariance import uncertainty

__all__ = ["evaluate", "baselines", "envelope_sensitivities", "stack_rows", "EVAL_POSES"]

#: poses of the envelope on which G's largest predicted error is taken
EVAL_POSES = 300
#: the largest predicted pointing error over the envelope is the square root of G
_WORST = GOptimal()


def envelope_sensitivities(dm: DesignModel, cand: Candidates) -> np.ndarray:
    """G's envelope: the unwhitened rows (arcsec per arcsec) at ``EVAL_POSES`` candidates."""
    idx = farthest_points(cand.first, cand.second, EVAL_POSES)
    return dm.numpy_rows(cand.first[idx], cand.second[idx]) * dm.noise_arcsec


def stack_rows(rows: np.ndarray) -> np.ndarray:
    """``(n, channels, p)`` -> the whitened Jacobian ``(channels * n, p)`` (channel-major)."""
    return np.transpose(rows, (1, 0, 2)).reshape(-1, rows.shape[-1])


def evaluate(dm: DesignModel, first, second, criterion: str | Criterion, sens,
             given_rows=None) -> Evaluation:  # fmt: skip
    """The :class:`Evaluation` of poses ``first, second`` (rad) plus ``given_rows``, by
    ``criterion`` (a name of :data:`~isp_jax.design.criteria.CRITERIA` or a criterion)."""
    criterion = get_criterion(criterion)
    first, second = np.atleast_1d(first), np.atleast_1d(second)
    rows = dm.numpy_rows(first, second)
    if given_rows is not None and len(given_rows):
        rows = np.concatenate([given_rows, rows])
    jac = stack_rows(rows)
    u = uncertainty(jac, dm.names, s2=1.0)
    info = jac.T @ jac
    value = float(criterion.values(info, sens))
    worst = float(np.sqrt(_WORST.values(info, sens))) if sens is not None else np.nan
    return Evaluation(
        n_poses=int(first.size),
        first_rad=np.asarray(first, dtype=np.float64),
        second_rad=np.asarray(second, dtype=np.float64),
        stderr_arcsec=dict(zip(dm.names, map(float, u.stderr_or_inf), strict=True)),
        criterion_value=value,
        max_error_arcsec=worst,
        observability=observability(jac, rows.shape[0]),
    )


def baselines(dm: DesignModel, env: Envelope, cand: Candidates, n: int, criterion: Criterion,
              sens, given_rows) -> dict[str, Evaluation | None]:  # fmt: skip
    """``"paper_grid"`` and ``"uniform"`` (of ``n`` poses) -> :class:`Evaluation`, or None
    for the paper's poses where they leave the envelope."""
    uf, us = uniform_poses(cand.first, cand.second, n)
    return {
        "paper_grid": _paper_baseline(dm, env, criterion, sens, given_rows),
        "uniform": evaluate(dm, uf, us, criterion, sens, given_rows),
    }


def _paper_baseline(dm, env, criterion, sens, given_rows) -> Evaluation | None:
    first, second = paper_poses()
    lo, hi = env.lo_rad - 1e-12, env.hi_rad + 1e-12
    inside = np.all((first >= lo[0]) & (first <= hi[0]) & (second >= lo[1]) & (second <= hi[1]))
    if not (inside and np.all(dm.visible(first, second))):
        return None
    rows = dm.numpy_rows(first, second)
    if not np.all(np.isfinite(rows)):
        return None
    return evaluate(dm, first, second, criterion, sens, given_rows)
