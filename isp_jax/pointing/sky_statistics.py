"""TPOINT's fit statistics: sky RMS and population standard deviation.

For the ``n`` fitted stars, with ``r_A = (A_obs - A_model) cos E`` and
``r_E = E_obs - E_model`` the on-sky residuals in arcsec, and ``m`` fitted
terms:

- **sky RMS** ``= sqrt(sum(r_A^2 + r_E^2) / n)``: the root mean square of
  each star's total offset on the sky (its great-circle distance from the
  model position, to first order in the residual);
- **population SD** ``= sqrt(sum(r_A^2 + r_E^2) / (n - m))``: the same sum
  corrected for the ``m`` fitted terms, i.e. ``sky RMS * sqrt(n / (n - m))``.

Both are what TPOINT prints after a fit (``Sky RMS``, ``Popn SD``); the
definitions follow pytelpoint's ``stats.skyrms`` and ``stats.psd``, written
"the way TPOINT does". Note the counts: ``n`` is stars, not residuals (each
star gives two), so the population SD is not the usual
``sqrt(chi^2 / (2n - m))`` per coordinate.
"""

from __future__ import annotations

import numpy as np

from isp_jax.problem import Problem

__all__ = ["sky_stats"]


def _on_sky_residuals(problem: Problem, theta) -> tuple[np.ndarray, np.ndarray]:
    """The fitted stars' ``(r_A cos E, r_E)`` in arcsec, masked stars dropped."""
    residuals = np.asarray(problem.residuals(np.asarray(theta, dtype=np.float64)))
    mask = np.asarray(problem.mask) > 0
    channels = np.asarray(problem.channels)
    r_az, r_el = residuals[channels == "az"], residuals[channels == "el"]
    used = mask[channels == "az"] & mask[channels == "el"]
    return r_az[used], r_el[used]


def sky_stats(problem: Problem, theta) -> dict[str, float | int]:
    """Sky RMS, population SD (module docstring) and per-coordinate RMS, arcsec.

    Returns ``{"sky_rms_arcsec", "popn_sd_arcsec", "az_sky_rms_arcsec",
    "el_rms_arcsec", "n_stars", "n_terms"}``; ``popn_sd_arcsec`` is NaN when
    there are no more stars than terms.
    """
    r_az, r_el = _on_sky_residuals(problem, theta)
    n, m = int(r_az.size), problem.n_params
    total = float(np.sum(r_az**2 + r_el**2))
    return {
        "sky_rms_arcsec": float(np.sqrt(total / n)) if n else float("nan"),
        "popn_sd_arcsec": float(np.sqrt(total / (n - m))) if n > m else float("nan"),
        "az_sky_rms_arcsec": float(np.sqrt(np.mean(r_az**2))) if n else float("nan"),
        "el_rms_arcsec": float(np.sqrt(np.mean(r_el**2))) if n else float("nan"),
        "n_stars": n,
        "n_terms": m,
    }
