"""Many nights as a hierarchical model: each night's terms drawn from a population.

TPOINT's terms are linear (:func:`isp_jax.selection.selection.design`: ``y_n = X_n theta_n
+ e_n`` per night n, rows ``dA cos E`` then ``dE``, arcsec). The model:

- night n's terms ``theta_n = mu + delta_n``, ``delta_n ~ N(0, T)``, ``T = diag(tau^2)``
  (a spread ``tau_j`` per term, learned from the nights);
- noise ``e_n ~ N(0, s_n^2 I)``: ``noise="shared"`` (default) one ``s`` for all nights;
  ``noise="per-night"`` gives each night its own ``s_n`` with ``log s_n ~ N(lambda,
  omega^2)`` (a noise population, so that an unseen night's noise is predicted too).
  Shared is the default because it predicted the held-out nights better: leaving one night
  out with 5 refresh stars (the pointing guide's table), its 95 % bands covered 93.8 %
  (MMT) and 90.3 % (AuxTel) of the held-out residuals, per-night noise's 83 % and 93 %
  (mean RMS 4.96 against 4.32" on the MMT, 27.7 against 28.6" on AuxTel; per-night noise
  with chains of 12,000 steps, converged for 7 of the 8 held-out nights).

**Marginal likelihood** (:mod:`isp_jax.selection.night_marginal`): ``theta_n`` is
integrated out analytically, ``y_n ~ N(X_n mu, X_n T X_n^T + s_n^2 I)``, in information
form, for all nights at once (padded to the largest star count with a mask).

**Priors** (weakly informative, fixed before looking at any held-out score): ``mu_j ~
N(0, 3600^2)`` arcsec; ``tau_j ~ half-Cauchy(0, c_j)``, ``c_j = 60"`` for the index terms
refreshed each night (``per_night``, default IA, IE), whose zero points move between
nights by tens of arcseconds, and ``c_j = 10"`` for the physical terms; ``s`` (shared) or
``lambda`` flat in ``log s`` (log-uniform); ``omega ~ half-normal(0, 1)`` (a factor ``e``
between nights' noise).

**Sampling.** Given the spreads and the noise, ``mu`` is Gaussian too, and integrating it
out as well (:func:`isp_jax.selection.night_marginal.collapsed_log_marginal`) leaves a
density of ``(log tau, log s)`` alone (or ``log tau, log s_n, lambda, log omega``).
emcee's differential-evolution moves (:mod:`isp_jax.bayes.emcee_driver`, fixed seed)
sample it from the mode's Laplace approximation, and each kept draw gets its ``mu`` drawn
from its exact conditional (:func:`isp_jax.selection.night_marginal.mean_posterior`): the
draws are of the joint posterior of ``(mu, log tau, log s)``. (Sampling ``mu`` with the
spreads mixed three to five times slower per step on the MMT nights: autocorrelation times
of 130-190 steps against 41.) The chain is judged by
:func:`isp_jax.bayes.diagnostics.diagnose` (50 autocorrelation times, split R-hat).

**Each night's terms**: per draw, Gaussian conditioning
(:func:`isp_jax.selection.night_marginal.night_terms`).

**An unseen night** (:func:`predict_unseen`): per draw ``theta ~ N(mu, T)`` and (per-night
noise) ``log s ~ N(lambda, omega^2)``; its stars' residuals are predicted by the mixture
over draws of ``N(x^T mu, x^T T x + s^2)``. **Refreshed** on its first K stars
(:func:`predict_night`): those stars are one more night of the model, sampled with the
others, so that all the new night's terms are conditioned on them (with shrinkage to the
population) and its noise ``s`` is that night's own; the other stars
are predicted by the mixture of ``N(x^T m, x^T V x + s^2)``. (Weighting the draws of the
other nights by the K stars' likelihood instead is the same posterior in principle, but
its effective sample size was 3 of 2,000 draws on the MMT nights.) A residual lies in the
central 68 % (95 %) band when its mixture CDF value is within 0.34 (0.475) of one half.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.selection.night_marginal import (
    MU_SCALE,
    collapsed_log_marginal,
    mean_posterior,
    night_statistics,
    night_terms,
    pad_nights,
)
from isp_jax.selection.selection import design

__all__ = ["HierarchicalPosterior", "sample_nights", "predict_night", "predict_unseen",
           "posterior_json", "NOISE_MODELS", "INDEX_SPREAD_SCALE",
           "PHYSICAL_SPREAD_SCALE"]  # fmt: skip

NOISE_MODELS = ("per-night", "shared")
INDEX_SPREAD_SCALE = 60.0  # arcsec: half-Cauchy scale of the index terms' spreads
PHYSICAL_SPREAD_SCALE = 10.0  # arcsec: half-Cauchy scale of the other terms' spreads
OMEGA_SCALE = 1.0  # half-normal scale of the nights' log-noise spread
LOG_BOX = (np.log(1e-4), np.log(1e5))  # support of every log scale (arcsec)
#: half-widths of the central 68 % and 95 % bands on the CDF scale
HALF_68, HALF_95 = 0.34, 0.475
DRAWS = 2000  # posterior draws kept for the predictions


# ---------------------------------------------------------------- the posterior
@dataclass(frozen=True)
class _Layout:
    """Where each sampled parameter sits (``mu`` is integrated out and drawn exactly)."""

    terms: tuple[str, ...]
    n_nights: int
    noise: str

    @property
    def names(self) -> tuple[str, ...]:
        out = [f"log_tau_{t}" for t in self.terms]
        if self.noise == "shared":
            return (*out, "log_s")
        return (*out, *(f"log_s_{n + 1}" for n in range(self.n_nights)), "lambda", "log_omega")

    def split(self, x, xp=jnp):
        """``tau, s (N,), lambda, omega`` of a sampled vector (``omega`` 0 if shared); ``x``
        may hold a leading batch axis (draws), ``xp`` is ``jax.numpy`` or ``numpy``."""
        p, n = len(self.terms), self.n_nights
        tau = xp.exp(x[..., :p])
        if self.noise == "shared":
            s = xp.broadcast_to(xp.exp(x[..., p : p + 1]), (*x.shape[:-1], n))
            return tau, s, x[..., p], 0.0 * x[..., p]
        return tau, xp.exp(x[..., p : p + n]), x[..., p + n], xp.exp(x[..., p + n + 1])


def _log_prior(layout: _Layout, x, scales):
    p = len(layout.terms)
    log_tau = x[:p]
    tau = jnp.exp(log_tau)  # half-Cauchy on tau, in log tau (Jacobian tau)
    lp = jnp.sum(log_tau - jnp.log1p((tau / scales) ** 2))
    if layout.noise == "per-night":
        n = layout.n_nights
        log_s, lam, log_omega = x[p : p + n], x[p + n], x[p + n + 1]
        omega = jnp.exp(log_omega)
        lp += jnp.sum(-0.5 * ((log_s - lam) / omega) ** 2 - log_omega)
        lp += log_omega - 0.5 * (omega / OMEGA_SCALE) ** 2
    return lp


def _box(layout: _Layout):
    lo = np.full(len(layout.names), LOG_BOX[0])
    hi = np.full(len(layout.names), LOG_BOX[1])
    if layout.noise == "per-night":
        lo[-1], hi[-1] = np.log(1e-3), np.log(10.0)  # log omega
    return lo, hi


@dataclass(frozen=True)
class _Density:
    """What :func:`isp_jax.bayes.emcee_driver.run_emcee` needs of a log-posterior."""

    names: tuple[str, ...]
    log_prob: object
    batch_jax: object

    def batch(self, xs) -> np.ndarray:
        return np.asarray(self.batch_jax(np.asarray(xs, dtype=np.float64)), dtype=np.float64)


def _density(layout: _Layout, stats: dict, scales: np.ndarray) -> _Density:
    stats = {k: jnp.asarray(v) for k, v in stats.items()}
    scales = jnp.asarray(scales)
    lo, hi = (jnp.asarray(b) for b in _box(layout))
    safe = 0.5 * (lo + hi)

    def log_prob(x):
        x = jnp.asarray(x, dtype=jnp.float64)
        inside = jnp.all((x >= lo) & (x <= hi))
        xs = jnp.where(inside, x, safe)
        tau, s, _, _ = layout.split(xs)
        lp = collapsed_log_marginal(tau, s, stats) + _log_prior(layout, xs, scales)
        return jnp.where(inside & jnp.isfinite(lp), lp, -jnp.inf)

    return _Density(layout.names, jax.jit(log_prob), jax.jit(jax.vmap(log_prob)))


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

    @property
    def layout(self) -> _Layout:
        return _Layout(self.terms, len(self.n_stars), self.noise)

    def parts(self, draws=None) -> dict:
        """The draws as ``mu, tau (n, p)``, ``s (n, N)``, ``lambda, omega (n,)`` (numpy)."""
        draws = self.draws if draws is None else draws
        p = len(self.terms)
        tau, s, lam, omega = self.layout.split(np.asarray(draws[:, p:]), np)
        mu = draws[:, :p]
        return {k: np.asarray(v) for k, v in
                dict(mu=mu, tau=tau, s=s, lam=lam, omega=omega).items()}  # fmt: skip

    def new_night_noise(self) -> np.ndarray:
        """Per draw, the noise ``s`` of an unseen night (per-night noise: drawn from the
        population with the posterior's seed; shared: the shared ``s``)."""
        part = self.parts()
        if self.noise == "shared":
            return part["s"][:, 0]
        z = np.random.default_rng(self.seed + 1).standard_normal(part["lam"].shape)
        return np.exp(part["lam"] + part["omega"] * z)

    def night_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Each night's terms: draws ``(n_draws, N, p)`` (Gaussian conditioning per draw plus
        a normal draw of the conditional) and their means ``(N, p)``."""
        part = self.parts()
        mean, cov = _night_terms_draws(part["mu"], part["tau"], part["s"], self.stats["gram"],
                                       self.stats["xty"])  # fmt: skip
        mean, cov = np.asarray(mean), np.asarray(cov)
        chol = np.linalg.cholesky(cov + 1e-12 * np.eye(cov.shape[-1]))
        z = np.random.default_rng(self.seed + 2).standard_normal(mean.shape)
        return mean + np.einsum("dnij,dnj->dni", chol, z), mean.mean(axis=0)

    def unseen_terms(self) -> np.ndarray:
        """Draws of an unseen night's terms ``theta ~ N(mu, T)``: ``(n_draws, p)``."""
        part = self.parts()
        z = np.random.default_rng(self.seed + 3).standard_normal(part["mu"].shape)
        return part["mu"] + part["tau"] * z

    def unseen_model(self) -> tuple[np.ndarray, np.ndarray]:
        """The unseen night's terms and covariance: ``E[mu]``, ``Cov(mu) + E[T]``."""
        part = self.parts()
        mu = part["mu"]
        cov = np.atleast_2d(np.cov(mu, rowvar=False)) + np.diag(np.mean(part["tau"] ** 2, 0))
        return mu.mean(axis=0), cov


def _nights(runs, terms, per_night):
    from isp_jax.models.tpoint.terms import parse_terms
    from isp_jax.pointing.refresh import DEFAULT_REFIT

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
    return mount, terms, wide, designs


def _mode(density: _Density, layout: _Layout, designs, scales):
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
        x0 += [log_s, [log_s.mean()], [np.log(max(log_s.std(), 0.1))]]
    x0 = np.concatenate(x0)
    lo, hi = _box(layout)
    x0 = np.clip(x0, lo + 1e-6, hi - 1e-6)
    value_grad = jax.jit(jax.value_and_grad(lambda x: -density.log_prob(x)))

    def fun(x):
        v, g = value_grad(x)
        return float(v), np.asarray(g, dtype=np.float64)

    bounds = list(zip(lo, hi, strict=True))
    best = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                    options={"maxiter": 5000})  # fmt: skip
    centre = best.x if np.isfinite(best.fun) else x0
    hess = np.asarray(jax.jit(jax.hessian(lambda x: -density.log_prob(x)))(jnp.asarray(centre)))
    try:
        cov = np.linalg.inv(0.5 * (hess + hess.T))
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        cov = np.diag(1.0 / np.maximum(np.abs(np.diag(hess)), 1e-6))
    return centre, cov


def _draw_means(layout: _Layout, stats: dict, sampled: np.ndarray, seed: int) -> np.ndarray:
    """Per sampled draw, ``mu`` drawn from its exact conditional (:func:`mean_posterior`)."""
    stats = {k: jnp.asarray(v) for k, v in stats.items()}

    def one(x):
        tau, s, _, _ = layout.split(x)
        return mean_posterior(tau, s, stats)

    mean, cov = (np.asarray(a) for a in jax.jit(jax.vmap(one))(jnp.asarray(sampled)))
    z = np.random.default_rng(seed + 4).standard_normal(mean.shape)
    return mean + np.einsum("dij,dj->di", np.linalg.cholesky(cov), z)


def sample_nights(
    runs: Sequence[PointingRun],
    terms=None,
    per_night=None,
    *,
    noise: str = "shared",
    walkers: int | None = None,
    steps: int = 6000,
    burn: int | None = None,
    seed: int = 0,
    progress: bool = False,
) -> HierarchicalPosterior:
    """Sample the hierarchical model of ``runs`` (module docstring): ``terms`` default the
    mount's standard terms; ``per_night`` the index terms with the wide spread prior
    (default IA, IE alt-az, IH, ID equatorial)."""
    from isp_jax.bayes.diagnostics import diagnose
    from isp_jax.bayes.emcee_driver import run_emcee

    if noise not in NOISE_MODELS:
        raise InputError(f"noise: {noise!r} is not one of {list(NOISE_MODELS)}")
    if steps < 4:
        raise InputError(f"steps must be at least 4, got {steps}")
    burn = steps // 4 if burn is None else burn
    if not 0 <= burn < steps:
        raise InputError(f"burn must be from 0 to steps - 1 = {steps - 1}, got {burn}")
    mount, terms, wide, designs = _nights(runs, terms, per_night)
    scales = np.array([INDEX_SPREAD_SCALE if t in wide else PHYSICAL_SPREAD_SCALE for t in terms])
    layout = _Layout(terms, len(runs), noise)
    stats = {k: np.asarray(v) for k, v in night_statistics(*pad_nights(designs)).items()}
    density = _density(layout, stats, scales)
    centre, cov = _mode(density, layout, designs, scales)
    ndim = len(layout.names)
    walkers = walkers or 2 * max(16, 2 * ndim)
    if walkers < 2 * ndim:
        raise InputError(f"walkers: {walkers} walkers for {ndim} parameters; give at least "
                         f"{2 * ndim}")  # fmt: skip
    rng = np.random.default_rng(seed)
    lo, hi = _box(layout)
    start = rng.multivariate_normal(centre, cov, size=walkers, method="cholesky")
    start = np.clip(start, lo + 1e-9, hi - 1e-9)
    chain = run_emcee(density, start, steps=steps, seed=seed, progress=progress)
    kept = chain.chain[burn:]
    diagnostics = diagnose(kept, names=layout.names, acceptance=chain.acceptance,
                           sampler="emcee", n_burn=burn)  # fmt: skip
    flat = kept.reshape(-1, ndim)
    pick = flat[np.linspace(0, flat.shape[0] - 1, min(DRAWS, flat.shape[0])).astype(int)]
    draws = np.concatenate([_draw_means(layout, stats, pick, seed), pick], axis=1)
    return HierarchicalPosterior(
        terms=terms, names=tuple(f"mu_{t}" for t in terms) + layout.names, noise=noise,
        per_night=wide, chain=chain.chain, log_prob=chain.log_prob, n_burn=burn, draws=draws,
        diagnostics=diagnostics,
        stats=stats, spread_scales=scales, n_stars=tuple(int(x.shape[0] // 2) for x, _ in designs),
        mount=mount, latitude_rad=float(runs[0].latitude_rad), mode=centre, seed=seed,
        meta={"walkers": walkers, "steps": steps, "wall_s": chain.wall_s},
    )  # fmt: skip


# ---------------------------------------------------------------- an unseen night
def _predictive(mu, tau, s, gram_a, xty_a, xb):
    """One draw's terms conditioned on a night's stars; the other stars' predictive means
    and variances ``x^T m``, ``x^T V x + s^2``."""
    mean, cov = night_terms(mu, tau, s, gram_a, xty_a)
    return xb @ mean, jnp.einsum("ij,jk,ik->i", xb, cov, xb) + s**2


#: each night's conditional terms at every draw: draws x nights
_night_terms_draws = jax.jit(jax.vmap(jax.vmap(night_terms, in_axes=(None, None, 0, 0, 0)),
                                      in_axes=(0, 0, 0, None, None)))  # fmt: skip
_predictive_draws = jax.jit(jax.vmap(_predictive, in_axes=(0, 0, 0, None, None, None)))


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


def predict_unseen(post: HierarchicalPosterior, run: PointingRun) -> dict:
    """The bare unseen-night prediction of every fitted star of ``run`` (no refresh stars):
    per draw ``theta ~ N(mu, T)`` and the new night's noise; ``{"rms_arcsec", "inside_68",
    "inside_95", "n_stars", "residuals", "pit"}``."""
    xb, yb = design(run, post.terms)
    part = post.parts()
    p = len(post.terms)
    mean, var = _predictive_draws(part["mu"], part["tau"], post.new_night_noise(),
                                  np.zeros((p, p)), np.zeros(p), xb)  # fmt: skip
    return _score(np.asarray(mean), np.asarray(var), yb)


def predict_night(
    others: Sequence[PointingRun], head: PointingRun, tail: PointingRun, **options
) -> tuple[HierarchicalPosterior, dict]:
    """A new night refreshed on the stars of ``head`` and scored on those of ``tail`` (the
    night's first K stars and the others, as the validation splits it):
    the hierarchical model is sampled on ``others`` plus ``head`` as one more night
    (:func:`sample_nights` with ``options``), so the refresh updates all the new night's
    terms with shrinkage, and the population, the spreads and the noise learn from its
    stars as from any night's; ``tail``'s residuals are predicted by the mixture over draws
    of ``N(x^T m, x^T V x + s^2)`` (``m``, ``V`` the new night's conditional terms, ``s``
    its noise). Returns the posterior and :func:`predict_unseen`'s dictionary."""
    post = sample_nights([*others, head], **options)
    xb, yb = design(tail, post.terms)
    part = post.parts()
    stats = {k: v[-1] for k, v in post.stats.items()}
    mean, var = _predictive_draws(part["mu"], part["tau"], part["s"][:, -1], stats["gram"],
                                  stats["xty"], xb)  # fmt: skip
    return post, _score(np.asarray(mean), np.asarray(var), yb)


# ---------------------------------------------------------------- posterior.json
def _summary(values: np.ndarray) -> dict:
    q = np.quantile(values, [0.025, 0.16, 0.5, 0.84, 0.975])
    return {"mean": float(np.mean(values)), "sd": float(np.std(values)), "median": float(q[2]),
            "ci68": [float(q[1]), float(q[3])], "ci95": [float(q[0]), float(q[4])],
            "unit": "arcsec"}  # fmt: skip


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
    noise = {"model": post.noise, "new_night_arcsec": _summary(post.new_night_noise())}
    if post.noise == "per-night":
        noise |= {"log_mean_lambda": _summary(part["lam"]) | {"unit": "log arcsec"},
                  "log_spread_omega": _summary(part["omega"]) | {"unit": "log arcsec"}}  # fmt: skip
    d = post.diagnostics
    reasons = [] if d.converged else [d.message]
    return {
        "kind": "tpoint_hierarchical", "sources": [str(s) for s in sources],
        "mount": post.mount, "terms": list(post.terms), "per_night": list(post.per_night),
        "priors": {"mu": f"normal(0, {MU_SCALE:g}) arcsec",
                   "tau": f"half-Cauchy(0, {INDEX_SPREAD_SCALE:g}) arcsec for "
                   f"{', '.join(post.per_night)}, half-Cauchy(0, {PHYSICAL_SPREAD_SCALE:g}) "
                   "arcsec for the others",
                   "noise": "log-uniform" if post.noise == "shared" else
                   "log s_n ~ normal(lambda, omega^2), lambda flat, omega half-normal(0, 1)"},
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
