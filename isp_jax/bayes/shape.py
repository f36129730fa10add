"""Is the posterior Gaussian, and does it agree with the least-squares (Laplace) errors?

Per parameter, from the draws (thresholds are well above the Monte Carlo
noise of a few thousand effective draws, e.g. ``sd(skewness) ≈ sqrt(6/n_eff)``):

- ``|skewness| > 0.5`` or ``|excess kurtosis| > 1``: visibly non-Gaussian;
- tails: the 95% half-width over ``1.96/1`` times the 68% half-width is off
  1 by more than 15%; asymmetry: upper over lower 68% half-width outside
  ``[2/3, 3/2]``;
- against Laplace: the 68% half-width over the least-squares stderr outside
  ``[0.8, 1.25]`` (or the stderr infinite: the term is not identified);
- prior-dominated: posterior sd above half the prior's sd (the data say little).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ShapeCheck", "shape_checks", "Z68", "Z95", "QUANTILES"]

Z68, Z95 = 0.9944578832097535, 1.959963984540054  # central 68% and 95% of N(0, 1)
QUANTILES = {"lo95": 2.5, "lo68": 16.0, "median": 50.0, "hi68": 84.0, "hi95": 97.5}


@dataclass(frozen=True)
class ShapeCheck:
    skewness: float
    excess_kurtosis: float
    tail_ratio: float  # (95% half-width / Z95) / (68% half-width / Z68); 1 for a Gaussian
    asymmetry: float  # (hi68 - median) / (median - lo68); 1 for a symmetric posterior
    width_vs_laplace: float  # (68% half-width / Z68) / Laplace stderr; 1 where they agree
    prior_fraction: float  # posterior sd / prior sd
    non_gaussian: tuple[str, ...]  # reasons, empty when Gaussian
    laplace_disagrees: bool
    prior_dominated: bool

    def to_json(self) -> dict:
        return {
            "skewness": self.skewness,
            "excess_kurtosis": self.excess_kurtosis,
            "tail_ratio": self.tail_ratio,
            "asymmetry": self.asymmetry,
            "width_vs_laplace": self.width_vs_laplace,
            "non_gaussian": list(self.non_gaussian),
            "laplace_disagrees": self.laplace_disagrees,
            "prior_dominated": self.prior_dominated,
        }


def _moments(x: np.ndarray) -> tuple[float, float]:
    d = x - x.mean()
    var = np.mean(d**2)
    if var <= 0:
        return 0.0, 0.0
    return float(np.mean(d**3) / var**1.5), float(np.mean(d**4) / var**2 - 3.0)


def _check(x: np.ndarray, laplace_sd: float, prior_sd: float) -> ShapeCheck:
    q = {k: float(np.percentile(x, p)) for k, p in QUANTILES.items()}
    w68, w95 = 0.5 * (q["hi68"] - q["lo68"]), 0.5 * (q["hi95"] - q["lo95"])
    skew, kurt = _moments(x)
    tail = (w95 / Z95) / (w68 / Z68) if w68 > 0 else float("nan")
    low = q["median"] - q["lo68"]
    asym = (q["hi68"] - q["median"]) / low if low > 0 else float("nan")
    vs_laplace = (w68 / Z68) / laplace_sd if 0 < laplace_sd < np.inf else float("nan")
    reasons = []
    if abs(skew) > 0.5:
        reasons.append(f"skewness {skew:+.2f}")
    if abs(kurt) > 1.0:
        reasons.append(f"excess kurtosis {kurt:+.2f}")
    if not abs(tail - 1.0) <= 0.15:
        reasons.append(f"95%/68% width ratio {tail:.2f} x Gaussian")
    if not 2 / 3 <= asym <= 1.5:
        reasons.append(f"asymmetric 68% interval ({asym:.2f})")
    prior_fraction = float(np.std(x) / prior_sd) if np.isfinite(prior_sd) else 0.0
    return ShapeCheck(
        skewness=skew,
        excess_kurtosis=kurt,
        tail_ratio=float(tail),
        asymmetry=float(asym),
        width_vs_laplace=float(vs_laplace),
        prior_fraction=prior_fraction,
        non_gaussian=tuple(reasons),
        laplace_disagrees=not 0.8 <= vs_laplace <= 1.25,
        prior_dominated=prior_fraction > 0.5,
    )


def shape_checks(samples, names, laplace_sd, prior_sd) -> dict[str, ShapeCheck]:
    """One :class:`ShapeCheck` per parameter of the flat ``(n, ndim)`` draws."""
    return {
        n: _check(samples[:, i], float(laplace_sd[i]), float(prior_sd[i]))
        for i, n in enumerate(names)
    }
