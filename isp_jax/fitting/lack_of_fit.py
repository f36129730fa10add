"""The lack-of-fit test of a grid with repeated readings: is the model adequate?

When poses were read more than once (:class:`isp_jax.data.Repeats`), the scatter of the
readings about their poses' means (the *pure error*, ``χ²_pe`` on ``ν_pe = Σ (k - 1)``
degrees of freedom) measures the readout noise whatever the model. The residuals of the
fit at the poses' means (``χ²_lof`` on ``ν_lof = n - m``: n measured means, m free terms)
measure the noise plus whatever the model misses. With an adequate model and Gaussian
noise both estimate the same variance, and::

    F = (χ²_lof / ν_lof) / (χ²_pe / ν_pe)  ~  F(ν_lof, ν_pe)

(the classical test of regression; for this nearly linear least squares the distribution
holds to first order). ``p`` is its upper tail: a small ``p`` says the residuals scatter
more than repeated readings of the same pose do, i.e. the model leaves a systematic error
(a term missing, a wrong setup) rather than noise. The verdict is not trusted below
:data:`ALPHA`; its false-alarm rate on adequate models, measured by simulation, is in
``tests/test_lack_of_fit.py``. The test does not depend on the stated σ (it cancels in
the ratio), only on the relative weights of the readings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ALPHA", "LackOfFit", "lack_of_fit", "f_survival"]

#: the p-value below which the verdict says the model misses a systematic error
ALPHA = 0.001


def f_survival(f: float, dof1: int, dof2: int) -> float:
    """``P(F > f)`` for ``F ~ F(dof1, dof2)``: the regularised incomplete beta function
    ``I_x(dof2/2, dof1/2)`` at ``x = dof2 / (dof2 + dof1 f)`` (plain Python: a verdict
    compiles nothing)."""
    if not f > 0:
        return 1.0
    return _betainc(dof2 / 2.0, dof1 / 2.0, dof2 / (dof2 + dof1 * f))


def _betainc(a: float, b: float, x: float) -> float:
    """``I_x(a, b)`` by its continued fraction (Lentz), on the side where it converges fast."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = (math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                 + a * math.log(x) + b * math.log1p(-x))  # fmt: skip
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _continued_fraction(a, b, x) / a
    return 1.0 - math.exp(log_front) * _continued_fraction(b, a, 1.0 - x) / b


def _continued_fraction(a: float, b: float, x: float) -> float:
    tiny, c, d = 1e-300, 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10_000):
        even = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m))
        odd = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
        for numerator in (even, odd):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


@dataclass(frozen=True)
class LackOfFit:
    """The test's numbers (module docstring).

    Attributes:
        f, p_value: the statistic and its upper tail.
        dof_lack, dof_pure: ``ν_lof`` and ``ν_pe``.
        chi2_lack, chi2_pure: ``χ²_lof`` and ``χ²_pe`` in units of the fit's σ.
        noise_arcsec: the readout noise the repeated readings estimate (one reading), or
            None when the grid's σ columns weighted them (then ``sqrt(χ²_pe/ν_pe)`` is the
            factor by which the stated σ is off).
        n_repeated_poses: the poses read more than once.
    """

    f: float
    p_value: float
    dof_lack: int
    dof_pure: int
    chi2_lack: float
    chi2_pure: float
    noise_arcsec: float | None
    n_repeated_poses: int

    @property
    def adequate(self) -> bool:
        return self.p_value >= ALPHA

    def to_json(self) -> dict:
        return {"f": self.f, "p_value": self.p_value, "dof_lack_of_fit": self.dof_lack,
                "dof_pure_error": self.dof_pure, "chi2_lack_of_fit": self.chi2_lack,
                "chi2_pure_error": self.chi2_pure, "pure_error_noise_arcsec": self.noise_arcsec,
                "n_repeated_poses": self.n_repeated_poses, "alpha": ALPHA,
                "adequate": self.adequate}  # fmt: skip

    def text(self) -> str:
        noise = ""
        if self.noise_arcsec is not None:
            noise = f"; their scatter estimates the noise at {self.noise_arcsec:.3g} arcsec"
        return (f"lack of fit F = {self.f:.3g} on ({self.dof_lack}, {self.dof_pure}) dof, "
                f"p = {self.p_value:.3g} ({self.n_repeated_poses} poses read repeatedly"
                f"{noise})")  # fmt: skip


def lack_of_fit(result) -> LackOfFit | None:
    """The test of a fitted grid with repeated readings, or None (no pose read twice, no
    lack-of-fit degrees of freedom, or no residual at all)."""
    pure = result.problem.info.pure_error
    if not pure or pure["dof"] < 1 or not pure["chi2"] > 0:
        return None
    data = result.problem.data
    mask = np.asarray(data["mask"], dtype=np.float64)
    whitened = np.asarray(result.residuals) / np.asarray(data["sigma"])
    chi2 = float(np.sum(mask * whitened**2))
    dof = int(np.sum(mask)) - len(result.names)
    if dof < 1:
        return None
    f = (chi2 / dof) / (pure["chi2"] / pure["dof"])
    return LackOfFit(f=float(f), p_value=f_survival(f, dof, pure["dof"]), dof_lack=dof,
                     dof_pure=int(pure["dof"]), chi2_lack=chi2, chi2_pure=float(pure["chi2"]),
                     noise_arcsec=pure["noise_arcsec"],
                     n_repeated_poses=int(pure["n_repeated_poses"]))  # fmt: skip
