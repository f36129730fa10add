"""The posterior predictive band of the compensated residual, per channel.

From :meth:`Posterior.predictive_residuals <isp_jax.bayes.posterior.Posterior.predictive_residuals>`
(draws of θ, and the same draws with measurement noise added): at each used residual
the central 95% and 68% of the predictive draws, the central 95% of the calibration
draws alone, and the residual at the posterior median. ``isp-jax sample``'s
``predictive.png`` draws these numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChannelBand", "PredictiveBand", "predictive_band", "BANDS", "DRAWS"]

#: the bands: name -> (the draws it is taken from, lower and upper percentile)
BANDS = {
    "predictive_95": ("predictive", 2.5, 97.5),
    "predictive_68": ("predictive", 16.0, 84.0),
    "calibration_95": ("calibration", 2.5, 97.5),
}
#: posterior draws the band is made of (at most: the samples kept, when fewer)
DRAWS = 400


@dataclass(frozen=True)
class ChannelBand:
    """One channel's band over its used residuals, in the problem's order.

    Attributes:
        observed: the residual at the posterior median of the terms.
        bands: :data:`BANDS`' names -> ``(lower, upper)`` arrays.
    """

    observed: np.ndarray
    bands: dict[str, tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class PredictiveBand:
    """The band of every channel (in the order the problem first lists them)."""

    channels: dict[str, ChannelBand]
    unit: str
    n_draws: int


def predictive_band(posterior, *, n_draws: int = DRAWS, seed: int = 0) -> PredictiveBand:
    """:class:`PredictiveBand` of ``posterior`` from ``n_draws`` draws (seeded by ``seed``)."""
    problem = posterior.problem
    r_theta, r_pred = posterior.predictive_residuals(n_draws=n_draws, seed=seed)
    draws = {"calibration": r_theta, "predictive": r_pred}
    observed = np.asarray(problem.residuals(posterior.median[: posterior.n_terms]))
    channels = np.asarray(problem.channels).astype(str)
    mask = np.asarray(problem.mask) > 0
    out = {}
    for ch in dict.fromkeys(channels.tolist()):
        rows = np.flatnonzero((channels == ch) & mask)
        bands = {name: tuple(np.percentile(draws[kind][:, rows], [lo, hi], axis=0))
                 for name, (kind, lo, hi) in BANDS.items()}  # fmt: skip
        out[ch] = ChannelBand(observed=observed[rows], bands=bands)
    return PredictiveBand(channels=out, unit=str(problem.residual_unit), n_draws=len(r_theta))
