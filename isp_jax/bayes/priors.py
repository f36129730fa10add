"""Priors on the free terms and on the per-channel noise, with their support boxes.

Every prior is a small frozen dataclass with a log density (up to a constant)
in ``jax.numpy`` and a support ``[lower, upper]``: outside it the
log-posterior is ``-inf`` (a uniform box), so emcee walkers and NUTS
trajectories can never wander into nonsense such as a negative noise level.

Defaults (documented in the report):

- calibration terms: ``Normal(0, 600 arcsec)`` truncated to ``±36000 arcsec``
  (10 degrees). Terms of a calibrated gimbal are seconds to a few arcminutes;
  this prior is weakly informative on the arcminute scale and only matters
  for combinations the grid does not identify well. The box is wide on
  purpose: a noisy grid (the embedded example has 720 arcsec of noise) can put
  the least-squares solution of a poorly identified term several arcminutes
  out, and the walkers must be able to start there; the report then says that
  the prior, not the data, sets that term's width.
- per-channel noise (when sampled): ``LogUniform(0.001, 36000) arcsec``
  (scale invariant), or ``HalfNormal(600 arcsec)`` on ``(0, 36000]`` on request.

Users set priors by name with :func:`parse_prior` strings such as
``"normal(0, 100)"``, ``"normal(0, 100, -500, 500)"``, ``"uniform(-50, 50)"``,
``"halfnormal(10)"`` or ``"loguniform(0.01, 100)"``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax.numpy as jnp

from isp_jax.errors import InputError

__all__ = [
    "Normal",
    "Uniform",
    "HalfNormal",
    "LogUniform",
    "Prior",
    "DEFAULT_TERM_PRIOR",
    "DEFAULT_SIGMA_PRIOR",
    "parse_prior",
    "resolve_priors",
]


@dataclass(frozen=True)
class Normal:
    """Normal(mean, sd) truncated to ``[lower, upper]`` (display units)."""

    mean: float
    sd: float
    lower: float = -math.inf
    upper: float = math.inf

    def log_density(self, x):
        return -0.5 * ((x - self.mean) / self.sd) ** 2

    def describe(self) -> str:
        box = (
            ""
            if math.isinf(self.lower) and math.isinf(self.upper)
            else (f" on [{self.lower:g}, {self.upper:g}]")
        )
        return f"Normal({self.mean:g}, {self.sd:g}){box}"


@dataclass(frozen=True)
class Uniform:
    """Uniform on ``[lower, upper]``."""

    lower: float
    upper: float

    def log_density(self, x):
        return jnp.zeros_like(x)

    def describe(self) -> str:
        return f"Uniform({self.lower:g}, {self.upper:g})"


@dataclass(frozen=True)
class HalfNormal:
    """Half-normal of scale ``scale`` on ``(0, upper]``: for noise levels."""

    scale: float
    lower: float = 0.0
    upper: float = math.inf

    def log_density(self, x):
        return -0.5 * (x / self.scale) ** 2

    def describe(self) -> str:
        return f"HalfNormal({self.scale:g})"


@dataclass(frozen=True)
class LogUniform:
    """Density ∝ 1/x on ``[lower, upper]`` (``lower > 0``): scale invariant."""

    lower: float
    upper: float

    def log_density(self, x):
        return -jnp.log(x)

    def describe(self) -> str:
        return f"LogUniform({self.lower:g}, {self.upper:g})"


Prior = Normal | Uniform | HalfNormal | LogUniform

DEFAULT_TERM_PRIOR = Normal(0.0, 600.0, -36000.0, 36000.0)
DEFAULT_SIGMA_PRIOR = LogUniform(1e-3, 36000.0)
SIGMA_PRIORS = {
    "log-uniform": DEFAULT_SIGMA_PRIOR,
    "half-normal": HalfNormal(600.0, 0.0, 36000.0),
}

_KINDS = {
    "normal": (Normal, (2, 4)),
    "uniform": (Uniform, (2, 2)),
    "halfnormal": (HalfNormal, (1, 3)),
    "loguniform": (LogUniform, (2, 2)),
}


def parse_prior(text: str) -> Prior:
    """A prior from ``"kind(a, b, ...)"`` (kinds: normal, uniform, halfnormal, loguniform)."""
    match = re.fullmatch(r"\s*([a-z_-]+)\s*\(([^()]*)\)\s*", text.lower())
    if match is None:
        raise InputError(f"prior {text!r}: expected e.g. 'normal(0, 600)' or 'uniform(-50, 50)'")
    kind = match.group(1).replace("-", "").replace("_", "")
    if kind not in _KINDS:
        raise InputError(f"prior {text!r}: unknown kind {kind!r}; use one of {sorted(_KINDS)}")
    cls, (n_min, n_max) = _KINDS[kind]
    try:
        args = [float(a) for a in match.group(2).split(",") if a.strip()]
    except ValueError as exc:
        raise InputError(f"prior {text!r}: arguments must be numbers") from exc
    if not n_min <= len(args) <= n_max:
        raise InputError(f"prior {text!r}: {kind} takes {n_min} to {n_max} numbers")
    return check_prior(cls(*args), text)


def check_prior(prior: Prior, label: str) -> Prior:
    """Refuse priors with an empty support or a non-positive scale."""
    if not prior.lower < prior.upper:
        raise InputError(f"prior {label!r}: lower bound must be below the upper bound")
    scale = getattr(prior, "sd", getattr(prior, "scale", 1.0))
    if not scale > 0:
        raise InputError(f"prior {label!r}: the scale must be positive")
    if isinstance(prior, LogUniform | HalfNormal) and prior.lower < 0:
        raise InputError(f"prior {label!r}: a noise prior needs lower >= 0")
    if isinstance(prior, LogUniform) and prior.lower <= 0:
        raise InputError(f"prior {label!r}: log-uniform needs lower > 0")
    return prior


def resolve_priors(
    names: Sequence[str], priors: Mapping[str, Prior | str] | None, default: Prior
) -> tuple[tuple[Prior, ...], dict[str, Prior | str]]:
    """One prior per name (the user's by name, strings parsed, else ``default``), and the
    user's priors that named none of ``names`` (the caller reports them)."""
    if priors is not None and not isinstance(priors, Mapping):
        raise InputError(f"priors must map term names to priors, got {type(priors).__name__}")
    priors = dict(priors or {})
    out = []
    for name in names:
        prior = priors.pop(name, default)
        out.append(parse_prior(prior) if isinstance(prior, str) else check_prior(prior, name))
    return tuple(out), priors
