"""Chain diagnostics that guard the user: acceptance, τ, effective sample size, R-hat.

- Integrated autocorrelation time ``τ`` per parameter: emcee's estimator
  (Sokal's automatic window, autocorrelation averaged over walkers) with
  ``tol=0`` so that short chains return an estimate instead of raising; we
  judge the length ourselves: a chain shorter than ``50 τ`` is flagged.
- Effective sample size ``n_eff = n_draws * n_chains / τ``.
- Rank-normalised split R-hat (Vehtari, Gelman, Simpson, Carpenter & Bürkner
  2021, "Rank-normalization, folding, and localization", eqs. 1-4): chains
  are split in halves, draws replaced by normal scores of their pooled
  ranks, and the larger of the bulk and the folded (tail) R-hat is kept.
  Written here (30 lines) rather than importing ArviZ: ArviZ 1.x needs
  Python >= 3.12 and the 0.x line brings pandas and xarray (110 MB). The largest
  R-hat of a converged chain is the sampler's own (``rhat_max``,
  :mod:`isp_jax.bayes.registry`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import emcee
import jax
import numpy as np
from jax.scipy.special import ndtri

from isp_jax.bayes.registry import get_sampler

__all__ = [
    "Diagnostics",
    "autocorr_time",
    "split_rhat",
    "rank_normal_scores",
    "diagnose",
    "MIN_TAU_MULTIPLE",
]

MIN_TAU_MULTIPLE = 50

_ndtri = jax.jit(ndtri)  # one compilation per shape, instead of one per eager primitive


@dataclass(frozen=True)
class Diagnostics:
    """What the chain says about itself; ``converged`` is the verdict, ``message`` why."""

    sampler: str
    acceptance: float
    tau: dict[str, float]
    n_eff: dict[str, float]
    rhat: dict[str, float]
    n_steps: int
    n_burn: int
    n_chains: int
    converged: bool
    message: str
    extra: dict = field(default_factory=dict)

    @property
    def tau_max(self) -> float:
        return max(self.tau.values())

    @property
    def length_in_tau(self) -> float:
        """The chain after burn-in in units of ``tau_max`` (:data:`MIN_TAU_MULTIPLE` needed)."""
        return (self.n_steps - self.n_burn) / self.tau_max

    def to_json(self) -> dict:
        return {
            "acceptance": self.acceptance,
            "tau": self.tau,
            "n_eff": self.n_eff,
            "rhat": self.rhat,
            "converged": self.converged,
            "message": self.message,
            "sampler": self.sampler,
            "n_steps": self.n_steps,
            "n_burn": self.n_burn,
            "n_chains": self.n_chains,
            **self.extra,
        }


def autocorr_time(chain: np.ndarray) -> np.ndarray:
    """τ per parameter of a ``(n_draws, n_chains, ndim)`` chain (emcee, ``tol=0``).

    A walker that never moved has a zero autocovariance: emcee divides by it
    (NaN, and a RuntimeWarning on stderr). The NaN stays (τ not finite: the
    verdict says the chain is not to be trusted); the warning is not shown.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(emcee.autocorr.integrated_time(chain, c=5, tol=0, quiet=True))


def rank_normal_scores(x: np.ndarray) -> np.ndarray:
    """Normal scores ``Φ⁻¹((r - 3/8) / (S + 1/4))`` of pooled average ranks ``r`` (eq. 1)."""
    flat = x.ravel()
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    upper = np.cumsum(counts)
    ranks = (upper - 0.5 * (counts - 1))[inverse]  # average rank of ties, 1-based
    z = np.asarray(_ndtri((ranks - 0.375) / (flat.size + 0.25)), dtype=np.float64)
    return z.reshape(x.shape)


def _rhat(x: np.ndarray) -> float:
    """Classic R-hat of ``(n_draws, n_chains)`` (Gelman et al., BDA3 eq. 11.4)."""
    n = x.shape[0]
    within = np.mean(np.var(x, axis=0, ddof=1))
    between = n * np.var(np.mean(x, axis=0), ddof=1)
    if within <= 0:
        return float("inf") if between > 0 else 1.0
    return float(np.sqrt(((n - 1) / n * within + between / n) / within))


def split_rhat(x: np.ndarray) -> float:
    """Rank-normalised split R-hat of ``(n_draws, n_chains)``: max of bulk and tail."""
    half = x.shape[0] // 2
    if half < 2:
        return float("nan")
    split = np.concatenate([x[:half], x[x.shape[0] - half :]], axis=1)
    bulk = _rhat(rank_normal_scores(split))
    tail = _rhat(rank_normal_scores(np.abs(split - np.median(split))))
    return max(bulk, tail)


MIN_ACCEPTANCE = 0.05  # below this the walkers are stuck, whatever τ says


def _verdict(sampler, n_draws, n_burn, tau, rhat, acceptance, resumable=True):
    """(converged, message): every reason the chain is not to be trusted yet, with a remedy
    (``resumable``: the chain can be continued, and the message says how)."""
    tau_max = float(np.max(tau))
    reasons = []
    if not np.isfinite(tau_max) or n_draws < MIN_TAU_MULTIPLE * tau_max:
        more = ""
        if np.isfinite(tau_max):
            need = int(np.ceil(1.2 * MIN_TAU_MULTIPLE * tau_max)) + n_burn
            how = "; resume=True, --resume, continues this chain" if resumable else ""
            more = f"; rerun with steps={need} or more (the command line's --steps{how})"
        reasons.append(
            f"the chain after burn-in ({n_draws} steps) is shorter than {MIN_TAU_MULTIPLE} "
            f"autocorrelation times ({MIN_TAU_MULTIPLE} x tau_max = "
            f"{MIN_TAU_MULTIPLE * tau_max:.0f}){more}"
        )
    worst = max(rhat.values()) if rhat else float("nan")
    rhat_max = get_sampler(sampler).rhat_max  # each sampler's own (bayes/registry.py)
    if not worst <= rhat_max:
        reasons.append(f"split R-hat {worst:.3f} > {rhat_max} (chains disagree)")
    if not acceptance >= MIN_ACCEPTANCE:
        reasons.append(f"acceptance fraction {acceptance:.3f} < {MIN_ACCEPTANCE} (walkers stuck)")
    if not reasons:
        return True, (
            f"converged: {n_draws} steps after burn-in = {n_draws / tau_max:.0f} tau_max, "
            f"R-hat <= {worst:.3f}, acceptance {acceptance:.2f}"
        )
    return False, "not to be trusted yet: " + "; ".join(reasons)


def diagnose(
    chain: np.ndarray,
    *,
    names: tuple[str, ...],
    acceptance: float,
    sampler: str,
    n_burn: int,
    extra: dict | None = None,
    resumable: bool = True,
) -> Diagnostics:
    """Diagnostics of the post-burn ``(n_draws, n_chains, ndim)`` chain; ``resumable``: the
    message names ``--resume`` (a chain that cannot be continued is told otherwise)."""
    n_draws, n_chains, _ = chain.shape
    tau = autocorr_time(chain) if n_draws > 1 else np.full(chain.shape[2], np.inf)
    rhat = {n: split_rhat(chain[:, :, i]) for i, n in enumerate(names)}
    n_eff = n_draws * n_chains / tau
    converged, message = _verdict(sampler, n_draws, n_burn, tau, rhat, acceptance, resumable)
    return Diagnostics(
        sampler=sampler,
        acceptance=float(acceptance),
        tau={n: float(t) for n, t in zip(names, tau, strict=True)},
        n_eff={n: float(e) for n, e in zip(names, n_eff, strict=True)},
        rhat=rhat,
        n_steps=int(n_draws + n_burn),
        n_burn=int(n_burn),
        n_chains=int(n_chains),
        converged=converged,
        message=message,
        extra=dict(extra or {}),
    )
