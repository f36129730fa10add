"""Many nights as a hierarchical model: each night's terms drawn from a population.

TPOINT's terms are linear (:func:`isp_jax.selection.selection.design`: ``y_n = X_n theta_n
+ e_n`` per night n, rows ``dA cos E`` then ``dE``, arcsec). The model:

- night n's terms ``theta_n = mu + delta_n``, ``delta_n ~ N(0, T)``, ``T = diag(tau^2)``
  (a spread ``tau_j`` per term, learned from the nights);
- noise ``e_n ~ N(0, s_n^2 I)``: ``noise="shared"`` (default) one ``s`` for all nights;
  ``noise="per-night"`` gives each night its own ``s_n`` with ``log s_n ~ N(lambda,
  omega^2)``, a noise population learned from the nights, so that a new night's noise is
  predicted (lognormal). A refreshed night's noise is that prediction too: its refresh
  stars cannot tell it (**A refreshed night's noise**, below); ``noise="auto"`` the one of
  the two of larger evidence (below). Shared stays the default: none of the three meets
  the held-out goal on both telescopes (``experiments/forecast_coverage.py``, the pointing
  guide's section 10: shared noise's 95 % bands hold 99 % on the MMT, per-night noise's
  and auto's 99 % on the AuxTel runs).

**Choosing the noise model** (``noise="auto"``, :func:`choose_noise`): the one of the two
of larger evidence on the nights (equal prior odds), each model's evidence by importance
sampling from the Student-t on its mode's Laplace approximation
(:mod:`isp_jax.selection.night_evidence`, with the prior constants that differ between
the models; the flat measure on ``log s`` and on ``lambda`` is the same). Per-night noise
nests the shared one (``omega`` may go to zero under its proper half-normal prior), so its
evidence pays for the freedom: on nights simulated from the telescopes' populations, each
held out in turn and the noise chosen on the other three (``experiments/
forecast_simulation.py --choice``), per-night noise was chosen on 0 of 20 folds of nights
sharing one noise (MMT and AuxTel), and on 20 of 20 (AuxTel) and 15 of 20 (MMT, noise
within a factor 1.3 between nights) of nights with their own. A refreshed night is never
seen by the choice: it is made on the nights before it.

**Marginal likelihood** (:mod:`isp_jax.selection.night_marginal`): ``theta_n`` is
integrated out analytically, ``y_n ~ N(X_n mu, X_n T X_n^T + s_n^2 I)``, in information
form, for all nights at once (padded to the largest star count with a mask).

**Priors** (weakly informative, fixed before looking at any held-out score): ``mu_j ~
N(0, 3600^2)`` arcsec; ``tau_j ~ half-Cauchy(0, c_j)``, ``c_j = 60"`` for the index terms
refreshed each night (``per_night``, default IA, IE), whose zero points move between
nights by tens of arcseconds, and ``c_j = 10"`` for the physical terms
(``spread_prior="fixed"``, the default). With few nights these scales are what the
spreads' posterior tails answer to (N nights' likelihood falls only as ``tau^-(N-1)`` for a
large spread): on simulated nights at an MMT-like population (spreads 1-11") they make the
held-out 68 % (95 %) bands hold 83 % (99.6 %) of the residuals, where ``spread_prior=
"nights"`` (:func:`nights_spread_scales`: ``c_j`` the spread of the nights' own fits) holds
the nominal rates (67 %, 95 %; at the AuxTel's population both hold 72-73 % and 97 %,
``experiments/forecast_simulation.py``). On the real MMT nights the
scaled prior's bands hold too little (44 % and 82 %: the real nights' later stars sit
further from their refreshed prediction than draws of the model do), so the fixed scales
stay the default; ``"nights"`` is the model's own calibration. ``s`` (shared) or
``lambda`` flat in ``log s`` (log-uniform); ``omega ~ half-normal(0, 1)`` (a factor ``e``
between nights' noise). ``lambda`` is integrated out of the sampled density analytically
(its flat prior leaves ``omega^-(N-1) exp(-sum_n (log s_n - mean)^2 / 2 omega^2)``: no
funnel between ``lambda`` and ``omega``) and drawn back per draw from its conditional
``N(mean_n log s_n, omega^2 / N)``.

**A heavier-tailed population** (``population="student"``, an option, not the default):
night n's terms ``mu + tau z_n / sqrt(w_n)``, one scale ``w_n ~ Gamma(nu/2, nu/2)`` per
night (``nu`` = :data:`STUDENT_DF`: a Student-t population whose nights jump as a whole).
Given the ``w_n`` each night is Gaussian with spreads ``tau / sqrt(w_n)``, so the marginal
above holds per night and the ``log w_n`` are sampled with the spreads (one more parameter
per night); the refreshed night's ``w`` is learned from its refresh stars, an unseen
night's drawn from its prior. Measured with the refresh's K = 5 (``experiments/
forecast_coverage.py --population student``, ``forecast_simulation.py --population
student``): on nights simulated from it the nights-scaled spread prior holds the nominal
rates (MMT 70 % and 94 %, AuxTel 72 % and 97 %, 16 held-out nights each) and the fixed
scales over-cover (MMT 81 % and 99 %); on the real nights it changes little (MMT 64 % and
100 % with the fixed scales, against 62 % and 99 %; 44 % and 86 % with the scaled ones,
against 44 % and 82 %; AuxTel 71 % and 95 %, 72 % and 96 %): no training night stands out
as a jump (their ``w`` 0.4-1.7) and five refresh stars move the held-out night's ``w``
little from its prior.

**Sampling.** Given the spreads and the noise, ``mu`` is Gaussian too, and integrating it
out as well (:func:`isp_jax.selection.night_marginal.collapsed_log_marginal`) leaves a
density of ``(log tau, log s)`` alone (or ``log tau, log s_n, log omega``), sampled by an
ensemble (:mod:`isp_jax.selection.night_sampler`, fixed seed, its steps compiled together)
from the mode's Laplace approximation: emcee's differential-evolution moves, and on half
the steps independence moves from a Student-t (4 degrees of freedom) on that
approximation, its scale widened by 1.2 (autocorrelation times of 14-21 steps on the MMT
nights against 40-60 with the DE moves alone). Each kept draw gets its ``mu`` drawn from
its exact conditional (:func:`isp_jax.selection.night_marginal.mean_posterior`): the
draws are of the joint posterior of ``(mu, log tau, log s)``. (Sampling ``mu`` with the
spreads mixed three to five times slower per step on the MMT nights.) The chain is judged
by :func:`isp_jax.bayes.diagnostics.diagnose` (50 autocorrelation times, split R-hat) and,
while it fails, **lengthened** (the same chain continued, a quarter burned) up to a bound
(``max_steps``, default four times the steps asked for); a chain still failing there is
not to be trusted and says so, with the bound and the lengths tried.

**The refresh stars and the rest of the night.** A night's first stars are observed before
the rest, and its zero points move during the night: on the MMT nights the first 5 stars
sit 1-2 sigma off, all one way, from a fit of the night's other stars (and so on the
AuxTel night of 2022-04-06). Refreshed on them as if they were the night's terms, the
index terms inherit that offset and the bands miss it (the held-out nights' terms lay at
Mahalanobis distances of 9-23 from the refreshed prediction, against 8 expected of 8
terms). With ``start_stars`` K (:func:`predict_night` sets it to the refresh's K) every
night's first K stars get their own **start-of-night offsets** of the index terms, two
more terms of the model (``start_IA``, ``start_IE``: the index terms' columns on those
stars only) drawn like the others from a population, mean and spread learned from the
nights (half-Cauchy(0, 10") on the spread): on the training nights the other stars tell
the offsets from the terms; on the refreshed night they widen, and shift, what its first
stars say of the rest of it.

**A refreshed night's noise** (per-night noise). ``s_n`` stands for all that the terms
leave at a star: the measurement error and a misfit that varies smoothly over the sky. A
night's first stars lie close together (the MMT's first 5 on 2025-03-26 are 2 places read
2 and 3 times, two of 2021-08-21's lie 1 deg apart, the AuxTel's of 2022-04-06 in one
quarter of the sky) and, fitted on them alone, the terms take that misfit up: the first 5
stars' scatter about their own least-squares fit of the standard terms (2 degrees of
freedom) is 0.03-1.5 times the noise of the rest of their night, below 0.12 times on three
of the eight nights in ``tests/data`` (each less likely than 1.5 % for a scatter with 2
degrees of freedom). Counted as the night's noise, as one more member of the noise
population, those stars pulled the refreshed MMT nights' noise to 0.02-0.1" (the other
nights' 0.6-1") and the population's spread ``omega`` up with it (median 1.0-1.5, a factor
3-4.5 between nights). So with ``refreshed`` (:func:`predict_night`) the last night's stars
keep a noise of their own, flat in ``log s`` like the shared noise and outside the noise
population, at which its terms are conditioned on them; the rest of the night's noise is a
new draw of the population learned from the other nights, ``log s ~ N(lambda, omega^2)``,
as an unseen night's. On nights simulated with per-night noise (``experiments/
forecast_simulation.py --noise per-night``) the nights-scaled spread priors hold 70 % and
94 % (MMT population, 32 held-out nights) and 79 % and 96 % (AuxTel, 24).

**Each night's terms**: per draw, Gaussian conditioning
(:func:`isp_jax.selection.night_marginal.night_terms`).

**An unseen night** (:func:`predict_unseen`): per draw ``theta ~ N(mu, T)`` and ``log s ~
N(lambda, omega^2)`` (:meth:`HierarchicalPosterior.noise_population`: the lognormal that
``model.json`` carries); its stars' residuals are predicted by the mixture
over draws of ``N(x^T mu, x^T T x + s^2)``. **Refreshed** on its first K stars
(:func:`predict_night`): those stars are one more night of the model, sampled with the
others, so that all the new night's terms are conditioned on them (with shrinkage to the
population) and its noise ``s`` is the shared one or, per-night, the noise population's
draw (above); the other stars are predicted by the mixture of ``N(x^T m, x^T V x +
s^2)``. (Weighting the draws of the other nights by the K stars' likelihood instead is the
same posterior in principle, but its effective sample size was 3 of 2,000 draws on the MMT
nights; predicting from the other nights' posterior alone, the refresh stars conditioning
only the new night's terms, pointed worse: MMT 6.74" against 3.82", per-night noise.) A
residual lies in the central 68 % (95 %) band when its mixture CDF value is within 0.34
(0.475) of one half.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.bayes.diagnostics import MIN_TAU_MULTIPLE, diagnose
from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.terms import parse_terms
from isp_jax.pointing.refresh import DEFAULT_REFIT
from isp_jax.runtime.caches import bounded_cache
from isp_jax.selection.night_evidence import importance_log_evidence
from isp_jax.selection.night_marginal import (
    MU_SCALE,
    collapsed_log_marginal,
    mean_posterior,
    night_statistics,
    night_terms,
    pad_nights,
)
from isp_jax.selection.night_sampler import run_chain
from isp_jax.selection.selection import design

__all__ = ["HierarchicalPosterior", "sample_nights", "predict_night", "predict_unseen",
           "refreshed_night", "score_refreshed",
           "posterior_json", "NOISE_MODELS", "NOISE_CHOICES", "choose_noise",
           "INDEX_SPREAD_SCALE", "PHYSICAL_SPREAD_SCALE"]  # fmt: skip

NOISE_MODELS = ("per-night", "shared")
#: what ``noise`` may be: a model, or ``"auto"``, the one of larger evidence on the nights
#: (:func:`choose_noise`)
NOISE_CHOICES = (*NOISE_MODELS, "auto")
INDEX_SPREAD_SCALE = 60.0  # arcsec: half-Cauchy scale of the index terms' spreads
PHYSICAL_SPREAD_SCALE = 10.0  # arcsec: half-Cauchy scale of the other terms' spreads
OMEGA_SCALE = 1.0  # half-normal scale of the nights' log-noise spread
LOG_BOX = (np.log(1e-4), np.log(1e5))  # support of every log scale (arcsec)
#: half-widths of the central 68 % and 95 % bands on the CDF scale
HALF_68, HALF_95 = 0.34, 0.475
DRAWS = 2000  # posterior draws kept for the predictions
#: the default bound of a lengthened chain, in multiples of the steps asked for
MAX_STEPS_FACTOR = 4
DEFAULT_NOISE = "shared"
#: the independence moves' Student-t proposal: the Laplace approximation at the mode, its
#: scale widened by this factor, with these degrees of freedom (heavier tails than the
#: posterior's, as an independence sampler needs)
PROPOSAL_SCALE, PROPOSAL_DF = 1.2, 4.0
#: the start-of-night offsets' names: this prefix and the index term's
START_PREFIX = "start_"
#: the spreads' prior scales: from the nights' own fits, or the fixed arcsecond scales
SPREAD_PRIORS = ("nights", "fixed")
DEFAULT_SPREAD_PRIOR = "fixed"
#: the night-to-night population of the terms: normal, or a Student-t scale mixture (one
#: scale ``w_n ~ Gamma(nu/2, nu/2)`` per night, :data:`STUDENT_DF` degrees of freedom)
POPULATIONS = ("normal", "student")
DEFAULT_POPULATION = "normal"
STUDENT_DF = 4.0


# ---------------------------------------------------------------- the posterior
@dataclass(frozen=True)
class _Layout:
    """Where each sampled parameter sits (``mu`` and, per-night noise, ``lambda`` are
    integrated out of the sampled density and drawn exactly)."""

    terms: tuple[str, ...]
    n_nights: int
    noise: str
    population: str = DEFAULT_POPULATION
    df: float = STUDENT_DF
    #: the last night is a refreshed night's first stars alone: with per-night noise their
    #: noise is their own, outside the noise population (module docstring)
    refreshed: bool = False

    @property
    def population_nights(self) -> int:
        """The nights whose noise is drawn from the noise population."""
        return self.n_nights - (self.refreshed and self.noise == "per-night")

    @property
    def names(self) -> tuple[str, ...]:
        out = [f"log_tau_{t}" for t in self.terms]
        if self.noise == "shared":
            out.append("log_s")
        else:
            out += [*(f"log_s_{n + 1}" for n in range(self.n_nights)), "log_omega"]
        if self.population == "student":
            out += [f"log_w_{n + 1}" for n in range(self.n_nights)]
        return tuple(out)

    def weights(self, x, xp=jnp):
        """The nights' scales ``w (..., N)`` of a sampled vector (all one when normal)."""
        if self.population == "student":
            return xp.exp(x[..., x.shape[-1] - self.n_nights :])
        return xp.ones((*x.shape[:-1], self.n_nights))

    def spreads(self, x, tau, xp=jnp):
        """The spreads the nights' terms are drawn with: ``tau`` itself when normal, one
        ``tau / sqrt(w_n)`` per night ``(..., N, p)`` when Student-t."""
        if self.population == "student":
            return tau[..., None, :] / xp.sqrt(self.weights(x, xp))[..., :, None]
        return tau

    def split(self, x, xp=jnp):
        """``tau (p,), s (N,), omega`` of a sampled vector (``omega`` 0 if shared); ``x``
        may hold a leading batch axis (draws), ``xp`` is ``jax.numpy`` or ``numpy``."""
        p, n = len(self.terms), self.n_nights
        tau = xp.exp(x[..., :p])
        if self.noise == "shared":
            s = xp.broadcast_to(xp.exp(x[..., p : p + 1]), (*x.shape[:-1], n))
            return tau, s, 0.0 * x[..., p]
        return tau, xp.exp(x[..., p : p + n]), xp.exp(x[..., p + n])


def _log_prior(layout: _Layout, x, scales):
    p, n = len(layout.terms), layout.n_nights
    log_tau = x[:p]
    tau = jnp.exp(log_tau)  # half-Cauchy on tau, in log tau (Jacobian tau)
    lp = jnp.sum(log_tau - jnp.log1p((tau / scales) ** 2))
    if layout.noise == "per-night":
        # log s_n ~ N(lambda, omega^2), lambda flat and integrated out analytically:
        # omega^-(N-1) exp(-sum (log s_n - mean)^2 / (2 omega^2)) (no lambda-omega funnel);
        # a refreshed night's first stars' noise (the last) is flat in log s, outside it
        m = layout.population_nights
        log_s, log_omega = x[p : p + m], x[p + n]
        omega = jnp.exp(log_omega)
        spread = jnp.sum((log_s - jnp.mean(log_s)) ** 2)
        lp += -(m - 1) * log_omega - 0.5 * spread / omega**2
        lp += log_omega - 0.5 * (omega / OMEGA_SCALE) ** 2  # half-normal, in log omega
    if layout.population == "student":
        # w_n ~ Gamma(nu/2, nu/2), in log w_n (Jacobian w_n)
        log_w = x[x.shape[-1] - n :]
        lp += jnp.sum(0.5 * layout.df * (log_w - jnp.exp(log_w)))
    return lp


def _box(layout: _Layout):
    lo = np.full(len(layout.names), LOG_BOX[0])
    hi = np.full(len(layout.names), LOG_BOX[1])
    if layout.noise == "per-night":
        k = layout.names.index("log_omega")
        lo[k], hi[k] = np.log(1e-3), np.log(10.0)
    return lo, hi


@bounded_cache(8)
def _log_density(layout: _Layout):
    """The sampled log-posterior of ``layout``, ``log_prob(x, data)`` with ``data =
    (stats, scales, lo, hi)`` (:func:`_data`): one function per layout, so that its
    compiled programs are reused for every set of nights of that shape."""

    def log_prob(x, data):
        stats, scales, lo, hi = data
        x = jnp.asarray(x, dtype=jnp.float64)
        inside = jnp.all((x >= lo) & (x <= hi))
        xs = jnp.where(inside, x, 0.5 * (lo + hi))
        tau, s, _ = layout.split(xs)
        lp = collapsed_log_marginal(layout.spreads(xs, tau), s, stats)
        lp += _log_prior(layout, xs, scales)
        return jnp.where(inside & jnp.isfinite(lp), lp, -jnp.inf)

    return log_prob


def _data(layout: _Layout, stats: dict, scales: np.ndarray) -> tuple:
    """The arguments of :func:`_log_density`'s function."""
    lo, hi = _box(layout)
    return ({k: jnp.asarray(v) for k, v in stats.items()}, jnp.asarray(scales),
            jnp.asarray(lo), jnp.asarray(hi))  # fmt: skip


@bounded_cache(8)
def _mode_programs(layout: _Layout):
    """The negative log-posterior's value and gradient, compiled once per layout."""
    log_prob = _log_density(layout)

    def neg(x, data):
        return -log_prob(x, data)

    return jax.jit(jax.value_and_grad(neg))


def _log_normaliser(layout: _Layout, scales: np.ndarray) -> float:
    """The constants :func:`_log_prior` leaves out, which differ between models: the
    half-Cauchy's ``2 / (pi c)``, per-night noise's ``(2 pi)^-(m-1)/2 m^-1/2`` (``lambda``
    integrated out) and the half-normal's ``sqrt(2 / pi) / scale``, the Student-t scales'
    Gamma normaliser. The flat measure on ``log s`` (shared) and ``lambda`` (per-night) is
    the same in both noise models and is left as it is."""
    from scipy.special import gammaln

    c = float(np.sum(np.log(2.0 / (np.pi * np.asarray(scales)))))
    if layout.noise == "per-night":
        m = layout.population_nights
        c += (-0.5 * (m - 1) * np.log(2.0 * np.pi) - 0.5 * np.log(m)
              + 0.5 * np.log(2.0 / np.pi) - np.log(OMEGA_SCALE))  # fmt: skip
    if layout.population == "student":
        a = 0.5 * layout.df
        c += layout.n_nights * float(a * np.log(a) - gammaln(a))
    return c


@bounded_cache(8)
def _density_batch(layout: _Layout):
    """:func:`_log_density` over a batch of parameter vectors, compiled once per layout."""
    return jax.jit(jax.vmap(_log_density(layout), in_axes=(0, None)))


def noise_evidence(designs, layout: _Layout, scales: np.ndarray, seed: int = 0) -> dict:
    """The evidence of ``layout``'s model of the nights ``designs`` (``[(X_n, y_n)]``):
    importance sampling from the Student-t on the mode's Laplace approximation
    (:func:`isp_jax.selection.night_evidence.importance_log_evidence`)."""
    stats = {k: np.asarray(v) for k, v in night_statistics(*pad_nights(designs)).items()}
    data = _data(layout, stats, scales)
    centre, cov = _mode(data, layout, designs, scales)
    batch, const = _density_batch(layout), _log_normaliser(layout, scales)
    return importance_log_evidence(
        lambda x: np.asarray(batch(jnp.asarray(x), data)) + const, centre,
        PROPOSAL_SCALE * np.linalg.cholesky(cov), PROPOSAL_DF, seed=seed)  # fmt: skip


def choose_noise(designs, terms, scales, population: str = DEFAULT_POPULATION,
                 student_df: float = STUDENT_DF, seed: int = 0) -> dict:  # fmt: skip
    """``noise="auto"``: the noise model of larger evidence on the nights ``designs``
    (equal prior odds; per-night noise nests the shared one, its spread ``omega`` able to
    go to zero under a proper prior, so its evidence pays for the extra freedom). Returns
    ``{"noise", "log_bayes_factor"`` (per-night against shared), ``"evidence"`` (each
    model's :func:`noise_evidence`), ``"nights"}``; with fewer than two nights, shared
    (no spread of the noise can be learned from one)."""
    if len(designs) < 2:
        return {"noise": "shared", "log_bayes_factor": None, "evidence": None,
                "nights": len(designs)}  # fmt: skip
    got = {noise: noise_evidence(designs, _Layout(tuple(terms), len(designs), noise,
                                                  population, float(student_df)),
                                 scales, seed)
           for noise in NOISE_MODELS}  # fmt: skip
    log_bf = got["per-night"]["log_evidence"] - got["shared"]["log_evidence"]
    return {"noise": "per-night" if log_bf > 0 else "shared", "log_bayes_factor": log_bf,
            "evidence": got, "nights": len(designs)}  # fmt: skip


@dataclass(frozen=True)
class HierarchicalPosterior:
    """The sampled hierarchical model of several nights (module docstring).

    Attributes:
        terms: the TPOINT terms; ``names`` the columns of ``draws``: ``mu_*`` (integrated
            out of the sampled density and drawn from its exact conditional per draw), then
            the sampled ``log_tau_*``, ``log_s`` or ``log_s_<n>``, ``lambda``, ``log_omega``.
        noise: ``"per-night"`` or ``"shared"``; ``per_night`` the index terms (wide prior).
        chain: the sampled parameters ``(n_steps, n_walkers, ndim)``, ``log_prob (n_steps,
            n_walkers)``.
        draws: thinned post-burn-in draws ``(n_draws, p + ndim)`` (``names``).
        diagnostics: :class:`isp_jax.bayes.diagnostics.Diagnostics` of the chain.
        stats: the nights' statistics (:func:`night_statistics`).
        spread_scales: the half-Cauchy scales of the spreads (arcsec).
        n_stars: stars per night; ``mount``, ``latitude_rad`` of the nights.
        mode: the posterior mode the walkers started from.
    """

    terms: tuple[str, ...]
    names: tuple[str, ...]
    noise: str
    per_night: tuple[str, ...]
    chain: np.ndarray
    log_prob: np.ndarray
    n_burn: int
    draws: np.ndarray
    diagnostics: object
    stats: dict
    spread_scales: np.ndarray
    n_stars: tuple[int, ...]
    mount: str = "altaz"
    latitude_rad: float = 0.0
    mode: np.ndarray | None = None
    seed: int = 0
    meta: dict = field(default_factory=dict)
    #: the terms' start-of-night offsets (``start_<term>``, the last of ``terms``), if any
    start_offsets: tuple[str, ...] = ()
    #: the terms' night-to-night population, ``"normal"`` or ``"student"`` (scales ``w_n``)
    population: str = DEFAULT_POPULATION
    #: the Student-t population's degrees of freedom ``nu``
    student_df: float = STUDENT_DF

    @property
    def base_terms(self) -> tuple[str, ...]:
        """The TPOINT terms, without the start-of-night offsets."""
        return self.terms[: len(self.terms) - len(self.start_offsets)]

    @property
    def layout(self) -> _Layout:
        return _Layout(self.terms, len(self.n_stars), self.noise, self.population,
                       self.student_df, bool(self.meta.get("refreshed", False)))  # fmt: skip

    def parts(self, draws=None) -> dict:
        """The draws as ``mu, tau (n, p)``, ``s, w (n, N)``, ``lam, omega (n,)`` (numpy;
        shared noise: ``lam = log s``, ``omega = 0``; normal population: ``w = 1``)."""
        draws = np.asarray(self.draws if draws is None else draws)
        p, ndim = len(self.terms), len(self.layout.names)
        sampled = draws[:, p : p + ndim]
        tau, s, omega = self.layout.split(sampled, np)
        lam = draws[:, p + ndim] if self.noise == "per-night" else np.log(s[:, 0])
        w = self.layout.weights(sampled, np)
        return {k: np.asarray(v) for k, v in
                dict(mu=draws[:, :p], tau=tau, s=s, lam=lam, omega=omega, w=w).items()}  # fmt: skip

    def night_spreads(self) -> np.ndarray:
        """Per draw and night the spreads its terms are drawn with, ``tau / sqrt(w_n)``
        ``(n_draws, N, p)`` (normal population: ``tau`` for every night)."""
        part = self.parts()
        return part["tau"][:, None, :] / np.sqrt(part["w"])[:, :, None]

    def new_night_weight(self) -> np.ndarray:
        """Per draw, the scale ``w`` of an unseen night's terms (their spread ``tau /
        sqrt(w)``): ``Gamma(nu/2, nu/2)`` drawn with the posterior's seed (normal: 1)."""
        n = self.draws.shape[0]
        if self.population != "student":
            return np.ones(n)
        rng = np.random.default_rng(self.seed + 6)
        return rng.gamma(0.5 * self.student_df, 2.0 / self.student_df, n)

    def new_night_noise(self) -> np.ndarray:
        """Per draw, the noise ``s`` of an unseen night: ``log s ~ N(lambda, omega^2)``
        drawn with the posterior's seed (shared noise: the shared ``s``)."""
        part = self.parts()
        z = np.random.default_rng(self.seed + 1).standard_normal(part["lam"].shape)
        return np.exp(part["lam"] + part["omega"] * z)

    def noise_population(self) -> dict:
        """The lognormal of a new night's noise (``model.json``'s ``noise.population``):
        ``log_sigma_mean`` E[lambda], ``log_sigma_sd`` sqrt(E[omega^2] + Var(lambda))
        (the spread between nights and the population mean's uncertainty), natural log of
        arcsec, and the nights it was learned from."""
        part = self.parts()
        sd = float(np.sqrt(np.mean(part["omega"] ** 2) + np.var(part["lam"])))
        return {"log_sigma_mean": float(np.mean(part["lam"])), "log_sigma_sd": sd,
                "n_nights": self.layout.population_nights}  # fmt: skip

    def night_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Each night's terms: draws ``(n_draws, N, p)`` (Gaussian conditioning per draw plus
        a normal draw of the conditional) and their means ``(N, p)``."""
        part = self.parts()
        mean, cov = _night_terms_draws(part["mu"], self.night_spreads(), part["s"],
                                       self.stats["gram"], self.stats["xty"])  # fmt: skip
        mean, cov = np.asarray(mean), np.asarray(cov)
        chol = np.linalg.cholesky(cov + 1e-12 * np.eye(cov.shape[-1]))
        z = np.random.default_rng(self.seed + 2).standard_normal(mean.shape)
        return mean + np.einsum("dnij,dnj->dni", chol, z), mean.mean(axis=0)

    def unseen_terms(self) -> np.ndarray:
        """Draws of an unseen night's terms ``theta ~ N(mu, T / w)``: ``(n_draws, p)``."""
        part = self.parts()
        z = np.random.default_rng(self.seed + 3).standard_normal(part["mu"].shape)
        return part["mu"] + part["tau"] * z / np.sqrt(self.new_night_weight())[:, None]

    def unseen_model(self) -> tuple[np.ndarray, np.ndarray]:
        """The unseen night's terms and covariance: ``E[mu]``, ``Cov(mu) + E[T / w]``."""
        part = self.parts()
        mu = part["mu"]
        spread2 = part["tau"] ** 2 / self.new_night_weight()[:, None]
        cov = np.atleast_2d(np.cov(mu, rowvar=False)) + np.diag(np.mean(spread2, 0))
        return mu.mean(axis=0), cov


def _with_start_offsets(x: np.ndarray, columns: Sequence[int], first: int) -> np.ndarray:
    """``x`` with the ``columns`` again, zero but on the rows of the night's ``first``
    stars (both coordinates): the start-of-night offsets of those terms."""
    n = x.shape[0] // 2
    rows = np.zeros(x.shape[0], bool)
    rows[: min(first, n)] = True
    rows[n : n + min(first, n)] = True
    return np.hstack([x, x[:, list(columns)] * rows[:, None]])


def _nights(runs, terms, per_night, start_stars: int = 0):
    if len(runs) < 2:
        raise InputError("a hierarchical model needs at least two nights")
    mount = getattr(runs[0], "mount", "altaz")
    if any(getattr(r, "mount", "altaz") != mount for r in runs):
        raise InputError("the nights must all be of one mount (alt-az or equatorial)")
    terms = tuple(parse_terms(terms, mount))
    wide = tuple(parse_terms(DEFAULT_REFIT[mount] if per_night is None else per_night, mount))
    designs = [design(r, terms) for r in runs]
    for run, (x, _) in zip(runs, designs, strict=True):
        if x.shape[0] < 2:
            raise InputError("a night without fitted stars", path=getattr(run, "source", None))
    start = ()
    if start_stars:
        columns = [terms.index(t) for t in wide]
        designs = [(_with_start_offsets(x, columns, start_stars), y) for x, y in designs]
        start = tuple(START_PREFIX + t for t in wide)
    return mount, (*terms, *start), wide, designs, start


def nights_spread_scales(designs, fallback: np.ndarray) -> np.ndarray:
    """The half-Cauchy scales of the spreads from the nights' own fits: per term, the
    standard deviation over the nights of their own least-squares values (``N - 1``
    divisor; it estimates ``tau^2`` plus the fits' error variance, so it sits at or above
    the spread), and never below the fits' RMS standard error (a spread cannot be told
    below what one night measures). Only nights whose own fit is determined (full column
    rank, residual degrees of freedom) count; with fewer than two, ``fallback``."""
    values, errors = [], []
    for x, y in designs:
        dof = y.size - x.shape[1]
        if dof < 1 or np.linalg.matrix_rank(x) < x.shape[1]:
            continue
        theta, *_ = np.linalg.lstsq(x, y, rcond=None)
        s2 = float(np.sum((y - x @ theta) ** 2) / dof)
        values.append(theta)
        errors.append(s2 * np.diag(np.linalg.inv(x.T @ x)))
    if len(values) < 2:
        return np.asarray(fallback, float)
    spread2 = np.var(np.asarray(values), axis=0, ddof=1)
    return np.sqrt(np.maximum(spread2, np.mean(errors, axis=0)))


def _mode(data: tuple, layout: _Layout, designs, scales):
    """The posterior mode (L-BFGS from the nights' own least-squares fits) and the Laplace
    covariance there."""
    from scipy.optimize import minimize

    p = len(layout.terms)
    own = np.array([np.linalg.lstsq(x, y, rcond=None)[0] for x, y in designs])
    noise = []
    for (x, y), theta in zip(designs, own, strict=True):
        dof = max(y.size - p, 1)
        noise.append(max(np.sqrt(np.sum((y - x @ theta) ** 2) / dof), 1e-3))
    spread = np.sqrt(np.var(own, axis=0) + (0.1 * scales) ** 2)
    x0 = [np.log(spread)]
    if layout.noise == "shared":
        x0.append([np.log(np.sqrt(np.mean(np.square(noise))))])
    else:
        log_s = np.log(noise)
        x0 += [log_s, [np.log(max(log_s.std(), 0.1))]]
    if layout.population == "student":
        x0.append(np.zeros(layout.n_nights))  # w_n = 1: the normal population
    x0 = np.concatenate(x0)
    lo, hi = _box(layout)
    x0 = np.clip(x0, lo + 1e-6, hi - 1e-6)
    value_grad = _mode_programs(layout)

    def fun(x):
        v, g = value_grad(x, data)
        return float(v), np.asarray(g, dtype=np.float64)

    bounds = list(zip(lo, hi, strict=True))
    best = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                    options={"maxiter": 5000})  # fmt: skip
    centre = best.x if np.isfinite(best.fun) else x0
    hess = _hessian(lambda x: fun(x)[1], centre, lo, hi)
    try:
        if not np.all(np.isfinite(hess)):
            raise np.linalg.LinAlgError("a Hessian that is not finite")
        cov = np.linalg.inv(0.5 * (hess + hess.T))
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        cov = np.diag(1.0 / np.maximum(np.abs(np.diag(hess)), 1e-6))
    return centre, cov


@bounded_cache(8)
def _means_program(layout: _Layout):
    """Per sampled draw, the means' conditional (:func:`mean_posterior`), compiled once per
    layout."""

    def one(x, stats):
        tau, s, _ = layout.split(x)
        return mean_posterior(layout.spreads(x, tau), s, stats)

    return jax.jit(jax.vmap(one, in_axes=(0, None)))


def _draw_means(layout: _Layout, stats: dict, sampled: np.ndarray, seed: int) -> np.ndarray:
    """Per sampled draw, ``mu`` drawn from its exact conditional (:func:`mean_posterior`)."""
    stats = {k: jnp.asarray(v) for k, v in stats.items()}
    mean, cov = (np.asarray(a) for a in _means_program(layout)(jnp.asarray(sampled), stats))
    z = np.random.default_rng(seed + 4).standard_normal(mean.shape)
    return mean + np.einsum("dij,dj->di", np.linalg.cholesky(cov), z)


def _hessian(grad, x: np.ndarray, lo, hi, step: float = 1e-4) -> np.ndarray:
    """Central differences of ``grad`` at ``x`` (log scales, of order one; one-sided at the
    box ``lo, hi``): the Laplace approximation's Hessian from the compiled gradient, without
    compiling a Hessian."""
    rows = []
    for e in np.eye(x.size):
        up, down = np.minimum(x + step * e, hi), np.maximum(x - step * e, lo)
        rows.append((grad(up) - grad(down)) / max(float(e @ (up - down)), 1e-12))
    return np.asarray(rows)


def _draw_log_noise_mean(layout: _Layout, sampled: np.ndarray, seed: int) -> np.ndarray:
    """Per-night noise: per draw, ``lambda | log s_n, omega ~ N(mean log s_n, omega^2 / N)``
    over the nights of the noise population (its flat prior integrated out of the sampled
    density, drawn back exactly)."""
    p, n, m = len(layout.terms), layout.n_nights, layout.population_nights
    log_s, omega = sampled[:, p : p + m], np.exp(sampled[:, p + n])
    z = np.random.default_rng(seed + 5).standard_normal(omega.shape)
    return log_s.mean(axis=1) + omega / np.sqrt(m) * z


def _lengthened(steps: int, tau_max: float, bound: int) -> int:
    """The next chain length: 50 tau_max after a quarter burned, with a 20 % margin, at
    least double the chain (tau itself is underestimated on short chains), at most
    ``bound``."""
    need = 1.2 * MIN_TAU_MULTIPLE * tau_max * 4.0 / 3.0 if np.isfinite(tau_max) else 0.0
    return int(min(bound, max(2 * steps, np.ceil(need))))


def _run_until_converged(layout, data, start, proposal, *, steps, max_steps, burn, seed, progress):
    """The ensemble sampler (:func:`isp_jax.selection.night_sampler.run_chain`) from
    ``start`` for ``steps``; while the diagnostics (50 tau, split R-hat) fail and the chain
    is shorter than ``max_steps``, the same chain is continued, its burn-in a quarter of its
    length unless ``burn`` is given. Returns the chain, the burn-in, the diagnostics and the
    lengths tried."""
    lengths, chain = [steps], None
    while True:
        chain = run_chain(_log_density(layout), data, start, steps=lengths[-1], seed=seed,
                          proposal=proposal, resume=chain, progress=progress)  # fmt: skip
        n_burn = lengths[-1] // 4 if burn is None else burn
        # the moves are emcee's (DE, red-blue): judged by emcee's rules
        diagnostics = diagnose(chain.chain[n_burn:], names=layout.names, sampler="emcee",
                               acceptance=chain.acceptance, n_burn=n_burn,
                               resumable=False)  # fmt: skip
        if diagnostics.converged or lengths[-1] >= max_steps:
            return chain, n_burn, diagnostics, lengths
        lengths.append(_lengthened(lengths[-1], diagnostics.tau_max, max_steps))


def _bound_message(diagnostics, lengths: list[int], max_steps: int) -> str:
    """The diagnostics' message with the lengthening said (and the bound when reached)."""
    text = diagnostics.message
    if diagnostics.converged:
        grown = f" (lengthened from {lengths[0]} steps)" if len(lengths) > 1 else ""
        return text + grown
    return (f"{text}; not converged within the bound of {max_steps} steps (--max-steps; "
            f"lengths tried: {', '.join(map(str, lengths))})")  # fmt: skip


def sample_nights(
    runs: Sequence[PointingRun],
    terms=None,
    per_night=None,
    *,
    noise: str = DEFAULT_NOISE,
    walkers: int | None = None,
    steps: int = 6000,
    max_steps: int | None = None,
    burn: int | None = None,
    seed: int = 0,
    progress: bool = False,
    start_stars: int = 0,
    spread_prior: str = DEFAULT_SPREAD_PRIOR,
    population: str = DEFAULT_POPULATION,
    student_df: float = STUDENT_DF,
    refreshed: bool = False,
) -> HierarchicalPosterior:
    """Sample the hierarchical model of ``runs`` (module docstring): ``terms`` default the
    mount's standard terms; ``per_night`` the index terms with the wide spread prior
    (default IA, IE alt-az, IH, ID equatorial). The chain is ``steps`` long, lengthened
    until its diagnostics pass up to ``max_steps`` (default :data:`MAX_STEPS_FACTOR` x
    ``steps``; ``max_steps = steps``: never lengthened). With ``start_stars`` K, each
    night's first K stars get start-of-night offsets of the index terms (module docstring:
    the refresh model). ``spread_prior`` ``"fixed"`` (default) scales the spreads'
    half-Cauchy priors by :data:`INDEX_SPREAD_SCALE` and :data:`PHYSICAL_SPREAD_SCALE`,
    ``"nights"`` by the nights' own fits (:func:`nights_spread_scales`; module docstring).
    ``population`` ``"normal"`` (default) or ``"student"``: each night's terms ``mu + tau z /
    sqrt(w_n)``, ``w_n ~ Gamma(nu/2, nu/2)`` (``nu`` = ``student_df``) sampled with the
    rest (module docstring). ``refreshed``: the last run is a new night's refresh stars
    alone (:func:`predict_night`); with per-night noise their noise is their own, not a
    member of the noise population (module docstring)."""
    if noise not in NOISE_CHOICES:
        raise InputError(f"noise: {noise!r} is not one of {list(NOISE_CHOICES)}")
    if steps < 4:
        raise InputError(f"steps must be at least 4, got {steps}")
    max_steps = MAX_STEPS_FACTOR * steps if max_steps is None else int(max_steps)
    if max_steps < steps:
        raise InputError(f"max_steps must be at least steps = {steps}, got {max_steps}")
    if burn is not None and not 0 <= burn < steps:
        raise InputError(f"burn must be from 0 to steps - 1 = {steps - 1}, got {burn}")
    if spread_prior not in SPREAD_PRIORS:
        raise InputError(f"spread_prior: {spread_prior!r} is not one of {list(SPREAD_PRIORS)}")
    if population not in POPULATIONS:
        raise InputError(f"population: {population!r} is not one of {list(POPULATIONS)}")
    if not student_df > 0:
        raise InputError(f"student_df must be positive, got {student_df}")
    mount, terms, wide, designs, offsets = _nights(runs, terms, per_night, start_stars)
    scales = np.array([INDEX_SPREAD_SCALE if t in wide else PHYSICAL_SPREAD_SCALE for t in terms])
    if spread_prior == "nights":
        scales = nights_spread_scales(designs, scales)
    choice = None
    if noise == "auto":  # chosen on the nights before the refreshed one (never its stars)
        choice = choose_noise(designs[:-1] if refreshed else designs, terms, scales,
                              population, student_df, seed)  # fmt: skip
        noise = choice["noise"]
    layout = _Layout(terms, len(runs), noise, population, float(student_df), bool(refreshed))
    stats = {k: np.asarray(v) for k, v in night_statistics(*pad_nights(designs)).items()}
    data = _data(layout, stats, scales)
    centre, cov = _mode(data, layout, designs, scales)
    ndim = len(layout.names)
    walkers = walkers or 2 * max(16, 2 * ndim)
    if walkers < 2 * ndim:
        raise InputError(f"walkers: {walkers} walkers for {ndim} parameters; give at least "
                         f"{2 * ndim}")  # fmt: skip
    rng = np.random.default_rng(seed)
    lo, hi = _box(layout)
    start = rng.multivariate_normal(centre, cov, size=walkers, method="cholesky")
    start = np.clip(start, lo + 1e-9, hi - 1e-9)
    proposal = (jnp.asarray(centre), jnp.asarray(PROPOSAL_SCALE * np.linalg.cholesky(cov)),
                PROPOSAL_DF)  # fmt: skip
    chain, burn, diagnostics, lengths = _run_until_converged(
        layout, data, start, proposal, steps=steps, max_steps=max_steps, burn=burn, seed=seed,
        progress=progress)  # fmt: skip
    diagnostics = dataclasses.replace(
        diagnostics, message=_bound_message(diagnostics, lengths, max_steps),
        extra={"max_steps": max_steps, "lengths": lengths})  # fmt: skip
    flat = chain.chain[burn:].reshape(-1, ndim)
    pick = flat[np.linspace(0, flat.shape[0] - 1, min(DRAWS, flat.shape[0])).astype(int)]
    columns = [_draw_means(layout, stats, pick, seed), pick]
    extra = ()
    if noise == "per-night":
        columns.append(_draw_log_noise_mean(layout, pick, seed)[:, None])
        extra = ("lambda",)
    return HierarchicalPosterior(
        terms=terms, names=tuple(f"mu_{t}" for t in terms) + layout.names + extra, noise=noise,
        per_night=wide, chain=chain.chain, log_prob=chain.log_prob, n_burn=burn,
        draws=np.concatenate(columns, axis=1), diagnostics=diagnostics,
        stats=stats, spread_scales=scales, n_stars=tuple(int(x.shape[0] // 2) for x, _ in designs),
        mount=mount, latitude_rad=float(runs[0].latitude_rad), mode=centre, seed=seed,
        start_offsets=offsets, population=population, student_df=float(student_df),
        meta={"walkers": walkers, "steps": lengths[-1], "wall_s": chain.wall_s,
              "max_steps": max_steps, "spread_prior": spread_prior,
              "refreshed": bool(refreshed), "noise_choice": choice},
    )  # fmt: skip


# ---------------------------------------------------------------- an unseen night
def _predictive(mu, tau, s_a, s, gram_a, xty_a, xb):
    """One draw's terms conditioned on a night's stars at their noise ``s_a``; the other
    stars' predictive means and variances ``x^T m``, ``x^T V x + s^2``."""
    mean, cov = night_terms(mu, tau, s_a, gram_a, xty_a)
    return xb @ mean, jnp.einsum("ij,jk,ik->i", xb, cov, xb) + s**2


#: each night's conditional terms at every draw (its own spreads): draws x nights
_night_terms_draws = jax.jit(jax.vmap(jax.vmap(night_terms, in_axes=(None, 0, 0, 0, 0)),
                                      in_axes=(0, 0, 0, None, None)))  # fmt: skip
_predictive_draws = jax.jit(jax.vmap(_predictive, in_axes=(0, 0, 0, 0, None, None, None)))


def _score(mean: np.ndarray, var: np.ndarray, yb: np.ndarray) -> dict:
    """The mixture over draws (rows) of ``N(mean, var)`` against the observed ``yb``."""
    from scipy.special import ndtr

    pit = np.mean(ndtr((yb[None, :] - mean) / np.sqrt(var)), axis=0)
    residual = yb - mean.mean(axis=0)
    n = residual.size // 2
    return {
        "rms_arcsec": float(np.sqrt(np.sum(residual**2) / n)),
        "inside_68": float(np.mean(np.abs(pit - 0.5) <= HALF_68)),
        "inside_95": float(np.mean(np.abs(pit - 0.5) <= HALF_95)),
        "n_stars": int(n),
        "residuals": residual,
        "pit": pit,
    }


def _later_stars(post: HierarchicalPosterior, run: PointingRun):
    """``(X, y)`` of stars after the first ones: the start-of-night offsets' columns zero."""
    x, y = design(run, post.base_terms)
    return np.hstack([x, np.zeros((x.shape[0], len(post.start_offsets)))]), y


def predict_unseen(post: HierarchicalPosterior, run: PointingRun) -> dict:
    """The bare unseen-night prediction of every fitted star of ``run`` (no refresh stars):
    per draw ``theta ~ N(mu, T)`` and the new night's noise; ``{"rms_arcsec", "inside_68",
    "inside_95", "n_stars", "residuals", "pit"}``."""
    xb, yb = _later_stars(post, run)
    part = post.parts()
    p = len(post.terms)
    tau = part["tau"] / np.sqrt(post.new_night_weight())[:, None]
    noise = post.new_night_noise()
    mean, var = _predictive_draws(part["mu"], tau, noise, noise, np.zeros((p, p)), np.zeros(p),
                                  xb)  # fmt: skip
    return _score(np.asarray(mean), np.asarray(var), yb)


def refreshed_night(post: HierarchicalPosterior) -> dict:
    """Per draw, what :func:`predict_night` predicts the rest of the refreshed night (the
    chain's last night) with: ``mu``, the night's spreads ``tau (n_draws, p)``, the noise
    ``s_refresh`` its terms are conditioned with on its refresh stars, and ``s`` the noise
    of its other stars. Shared noise: both the shared one. Per-night noise: ``s_refresh``
    the refresh stars' own, ``s`` a draw of the noise population (module docstring: a
    night's first stars cannot tell its noise)."""
    part = post.parts()
    own = part["s"][:, -1]
    rest = post.new_night_noise() if post.layout.population_nights < len(post.n_stars) else own
    stats = {k: np.asarray(v[-1]) for k, v in post.stats.items()}
    return {"mu": part["mu"], "tau": post.night_spreads()[:, -1], "s_refresh": own, "s": rest,
            "gram": stats["gram"], "xty": stats["xty"]}  # fmt: skip


def predict_night(
    others: Sequence[PointingRun],
    head: PointingRun,
    tail: PointingRun,
    *,
    start_offsets: bool = True,
    **options,
) -> tuple[HierarchicalPosterior, dict]:
    """A new night refreshed on the stars of ``head`` and scored on those of ``tail`` (the
    night's first K stars and the others, as the validation splits it):
    the hierarchical model is sampled on ``others`` plus ``head`` as one more night
    (:func:`sample_nights` with ``options``, ``refreshed``), so the refresh updates all the
    new night's terms with shrinkage, and the population and the spreads learn from its
    stars as from any night's; ``tail``'s residuals are predicted by the mixture over
    draws of ``N(x^T m, x^T V x + s^2)`` (:func:`score_refreshed`: ``m``, ``V`` the new
    night's conditional terms, ``s`` its noise: the shared one, or per-night a draw of the
    noise population). With ``start_offsets`` (default), every night's first K stars (K
    those of ``head``) carry the start-of-night offsets of the index terms (module
    docstring), so that how far a night's first stars mislead about the rest of it is
    learned from the other nights. Returns the posterior and :func:`predict_unseen`'s
    dictionary with the new night's median ``noise_arcsec``."""
    first = int(np.sum(~np.asarray(head.masked, bool))) if start_offsets else 0
    post = sample_nights([*others, head], start_stars=first, refreshed=True, **options)
    return post, score_refreshed(post, tail)


def score_refreshed(post: HierarchicalPosterior, tail: PointingRun) -> dict:
    """``tail``'s residuals against the mixture over draws of ``N(x^T m, x^T V x + s^2)``,
    the refreshed night's terms conditioned on its refresh stars (:func:`refreshed_night`):
    :func:`predict_unseen`'s dictionary with the night's median ``noise_arcsec``."""
    xb, yb = _later_stars(post, tail)
    new = refreshed_night(post)
    mean, var = _predictive_draws(new["mu"], new["tau"], new["s_refresh"], new["s"],
                                  new["gram"], new["xty"], xb)  # fmt: skip
    got = _score(np.asarray(mean), np.asarray(var), yb)
    return got | {"noise_arcsec": float(np.median(new["s"]))}


# ---------------------------------------------------------------- posterior.json
def _summary(values: np.ndarray) -> dict:
    q = np.quantile(values, [0.025, 0.16, 0.5, 0.84, 0.975])
    return {"mean": float(np.mean(values)), "sd": float(np.std(values)), "median": float(q[2]),
            "ci68": [float(q[1]), float(q[3])], "ci95": [float(q[0]), float(q[4])],
            "unit": "arcsec"}  # fmt: skip


def _spread_prior_text(post: HierarchicalPosterior) -> str:
    if post.meta.get("spread_prior", DEFAULT_SPREAD_PRIOR) == "nights":
        return ("half-Cauchy(0, c) arcsec, c per term the spread of the nights' own fits "
                "(population.<term>.spread_prior)")  # fmt: skip
    return (
        f"half-Cauchy(0, {INDEX_SPREAD_SCALE:g}) arcsec for {', '.join(post.per_night)}, "
        f"half-Cauchy(0, {PHYSICAL_SPREAD_SCALE:g}) arcsec for the others"
    )


def posterior_json(post: HierarchicalPosterior, sources: Sequence[str]) -> dict:
    """``posterior.json`` of ``isp-jax sample A.dat B.dat ...``: the population (means and
    spreads), the noise, each night's terms, the unseen night's terms, diagnostics and the
    verdict (trusted when the chain converged)."""
    part = post.parts()
    night_draws, _ = post.night_terms()
    unseen = post.unseen_terms()
    value, cov = post.unseen_model()
    population = {t: {"mean": _summary(part["mu"][:, j]), "spread": _summary(part["tau"][:, j]),
                      "spread_prior": f"half-Cauchy(0, {post.spread_scales[j]:g}) arcsec"}
                  for j, t in enumerate(post.terms)}  # fmt: skip
    nights = [{"source": str(src), "n_stars": post.n_stars[n],
               "noise_arcsec": _summary(part["s"][:, n]),
               "terms": {t: _summary(night_draws[:, n, j]) for j, t in enumerate(post.terms)}}
              for n, src in enumerate(sources)]  # fmt: skip
    if post.population == "student":  # each night's scale w: a night that jumped has w << 1
        for n, night in enumerate(nights):
            night["scale_w"] = _summary(part["w"][:, n]) | {"unit": "1"}
    noise = {
        "model": post.noise,
        "new_night_arcsec": _summary(post.new_night_noise()),
        "population": post.noise_population(),
    }
    if post.meta.get("noise_choice") is not None:  # noise="auto": what chose the model
        noise["choice"] = post.meta["noise_choice"]
    if post.noise == "per-night":
        noise |= {"log_mean_lambda": _summary(part["lam"]) | {"unit": "log arcsec"},
                  "log_spread_omega": _summary(part["omega"]) | {"unit": "log arcsec"}}  # fmt: skip
    d = post.diagnostics
    reasons = [] if d.converged else [d.message]
    return {
        "kind": "tpoint_hierarchical", "sources": [str(s) for s in sources],
        "mount": post.mount, "terms": list(post.terms), "per_night": list(post.per_night),
        "priors": {"mu": f"normal(0, {MU_SCALE:g}) arcsec",
                   "tau": _spread_prior_text(post),
                   "population": "normal" if post.population == "normal" else
                   f"student-t: theta_n = mu + tau z / sqrt(w_n), w_n ~ gamma("
                   f"{post.student_df / 2:g}, rate {post.student_df / 2:g}) per night",
                   "noise": "log-uniform" if post.noise == "shared" else
                   "log s_n ~ normal(lambda, omega^2), lambda flat (integrated out), omega "
                   "half-normal(0, 1)"},
        "population": population, "noise": noise, "nights": nights,
        "unseen_night": {
            "terms": {t: _summary(unseen[:, j]) | {
                "value": float(value[j]), "stderr": float(np.sqrt(cov[j, j])),
                "population_mean": float(np.mean(part["mu"][:, j])),
                "spread": float(np.median(part["tau"][:, j]))}
                for j, t in enumerate(post.terms)},
            "noise_arcsec": noise["new_night_arcsec"],
            "covariance": {"names": list(post.terms), "unit": "arcsec^2", "matrix": cov.tolist()},
        },
        "diagnostics": d.to_json() | {"walkers": post.meta.get("walkers")},
        "converged": d.converged,
        "verdict": {"trusted": d.converged, "reasons": reasons},
    }  # fmt: skip
