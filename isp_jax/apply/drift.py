"""Has the gimbal drifted? Two calibrations of one instrument compared term by term.

For every term of either calibration (a term absent or held fixed has its value and no
variance) the drift is ``d = current - baseline`` (arcsec) with, the two calibrations
being independent measurements, the covariance ``C = C_baseline + C_current`` of the
terms free in either. Each term's drift in sigma is ``d_i / sqrt(C_ii)``. The verdict is
a joint test: ``chi2 = dᵀ C⁺ d`` with ``rank(C)`` degrees of freedom (``C⁺`` the
pseudo-inverse, as the covariance rule of :mod:`isp_jax.information.covariance`), against
its :data:`LEVEL` upper quantile:

- ``holds``: no drift beyond the calibrations' own uncertainty (p >= :data:`LEVEL`);
- ``recalibrate``: the terms moved by more than their uncertainties allow (p <
  :data:`LEVEL`); the terms with ``|z| >= `` :data:`Z_FLAG` are named;
- ``undetermined``: a calibration has no covariance, the two are of different model
  kinds or setups, or a term that changed has no variance in either.

A term drifting by less than its uncertainty is not evidence of a change: the verdict
does not look at the size of ``d`` alone.

:func:`isp_jax.apply.forecast.forecast_check` is the check of one calibration on new
data (``isp-jax apply``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.apply.calibration import Calibration
from isp_jax.outputs import json_number

__all__ = ["Drift", "compare", "LEVEL", "Z_FLAG", "VERDICTS"]

LEVEL = 0.01
Z_FLAG = 3.0
VERDICTS = ("holds", "recalibrate", "undetermined")


@dataclass(frozen=True)
class Drift:
    """The comparison of two calibrations (module docstring).

    Attributes:
        names: every term of either calibration.
        baseline, current, drift: arcsec per term.
        sigma: the drift's standard deviation per term (arcsec; 0 for a term fixed in both).
        z: ``drift / sigma`` (NaN where sigma is 0).
        chi2, dof, p_value: the joint test (None when undetermined).
        verdict: one of :data:`VERDICTS`; reason: one line saying why.
        flagged: the terms with ``|z| >= Z_FLAG``.
    """

    names: tuple[str, ...]
    baseline: np.ndarray
    current: np.ndarray
    drift: np.ndarray
    sigma: np.ndarray
    z: np.ndarray
    chi2: float | None
    dof: int
    p_value: float | None
    verdict: str
    reason: str
    flagged: tuple[str, ...]

    def to_json(self) -> dict:
        num = json_number
        return {
            "verdict": self.verdict, "reason": self.reason, "level": LEVEL,
            "chi2": num(self.chi2), "dof": int(self.dof), "p_value": num(self.p_value),
            "flagged": list(self.flagged),
            "terms": {n: {"baseline_arcsec": num(b), "current_arcsec": num(c),
                          "drift_arcsec": num(d), "sigma_arcsec": num(s), "z": num(z)}
                      for n, b, c, d, s, z in zip(self.names, self.baseline, self.current,
                                                  self.drift, self.sigma, self.z, strict=True)},
        }  # fmt: skip


def _covariance(model: Calibration, names) -> np.ndarray | None:
    out = np.zeros((len(names), len(names)))
    if not model.names:
        return out
    if model.covariance is None:
        return None
    index = [names.index(n) for n in model.names]
    out[np.ix_(index, index)] = model.covariance
    return out


def _structure(model: Calibration):
    return model.kind, None if model.setup is None else model.setup.name, model.mount


def compare(baseline: Calibration, current: Calibration) -> Drift:
    """The drift of every term from ``baseline`` to ``current`` (module docstring)."""
    from scipy import stats

    names = tuple(dict.fromkeys((*baseline.terms, *current.terms)))
    b = np.array([baseline.terms.get(n, 0.0) for n in names])
    c = np.array([current.terms.get(n, 0.0) for n in names])
    d = c - b
    cov_b, cov_c = _covariance(baseline, list(names)), _covariance(current, list(names))
    nan = np.full(len(names), np.nan)

    def undetermined(reason, sigma=nan):
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(sigma > 0, d / sigma, np.nan)
        return Drift(names, b, c, d, sigma, z, None, 0, None, "undetermined", reason, ())

    if _structure(baseline) != _structure(current):
        return undetermined(f"different models: {_structure(baseline)} and "
                            f"{_structure(current)}")  # fmt: skip
    if cov_b is None or cov_c is None:
        return undetermined("a calibration has no covariance of its free terms")
    cov = cov_b + cov_c
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    fixed_changed = [n for n, s, x in zip(names, sigma, d, strict=True) if s == 0 and x != 0]
    if fixed_changed:
        return undetermined(f"terms without a variance changed: {', '.join(fixed_changed)}",
                            sigma)  # fmt: skip
    free = sigma > 0
    sub = cov[np.ix_(free, free)]
    scale = np.sqrt(np.diag(sub))
    corr = sub / np.outer(scale, scale)
    w, v = np.linalg.eigh(corr)
    keep = w > w.max() * 1e-10
    dof = int(keep.sum())
    x = v[:, keep].T @ (d[free] / scale)
    chi2 = float(np.sum(x**2 / w[keep]))
    p = float(stats.chi2.sf(chi2, dof)) if dof else 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(free, d / sigma, np.nan)
    flagged = tuple(n for n, zi in zip(names, z, strict=True) if np.isfinite(zi)
                    and abs(zi) >= Z_FLAG)  # fmt: skip
    if p < LEVEL:
        worst = names[int(np.nanargmax(np.abs(z)))]
        reason = (f"the terms moved beyond their uncertainty: chi2 {chi2:.1f} on {dof} dof, "
                  f"p = {p:.2g} < {LEVEL:g}; largest drift {worst} "
                  f"{z[names.index(worst)]:+.1f} sigma")  # fmt: skip
        verdict = "recalibrate"
    else:
        reason = (f"no drift beyond the calibrations' uncertainty: chi2 {chi2:.1f} on {dof} "
                  f"dof, p = {p:.2g} >= {LEVEL:g}")  # fmt: skip
        verdict = "holds"
    return Drift(names, b, c, d, sigma, z, chi2, dof, p, verdict, reason, flagged)
