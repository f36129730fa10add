"""The :class:`Posterior`: draws, intervals per term in its unit, diagnostics, JSON."""

from __future__ import annotations

import html
import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.bayes.diagnostics import Diagnostics
from isp_jax.bayes.logpost import channel_index
from isp_jax.bayes.priors import Normal, Prior, Uniform
from isp_jax.bayes.shape import QUANTILES, ShapeCheck, shape_checks
from isp_jax.errors import InputError
from isp_jax.outputs import strict_json
from isp_jax.problem import Problem

__all__ = ["Posterior", "prior_sd"]


def prior_sd(prior: Prior) -> float:
    """The prior's standard deviation (``inf`` for the scale-free noise priors)."""
    if isinstance(prior, Normal):
        return prior.sd
    if isinstance(prior, Uniform):
        return (prior.upper - prior.lower) / math.sqrt(12.0)
    return math.inf


@dataclass(frozen=True, eq=False)
class Posterior:
    """Draws from the posterior of a :class:`~isp_jax.problem.Problem`.

    Attributes:
        names, units: parameters (the free terms, then ``sigma_<channel>`` when
            the noise is sampled) and their display units.
        samples: flat draws after burn-in, ``(n_samples, ndim)``.
        chain: every step, burn-in included, ``(n_steps, n_chains, ndim)`` (emcee:
            chains are walkers; NUTS: warm-up is not kept, ``n_burn`` is 0).
        log_prob: ``(n_steps, n_chains)``.
        n_burn: steps of ``chain`` discarded before ``samples``.
        diagnostics: acceptance, τ, n_eff, R-hat and the convergence verdict.
        laplace_stderr: least-squares (Laplace) standard errors, ``inf`` where a
            term is not identified by the data.
        laplace_center: the least-squares solution (the start's center).
        laplace_covariance: the matching covariance (``None`` if not identified).
        priors: the prior of each parameter.
        problem: the problem sampled (for the posterior predictive).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    samples: np.ndarray
    chain: np.ndarray
    log_prob: np.ndarray
    n_burn: int
    diagnostics: Diagnostics
    laplace_stderr: np.ndarray
    laplace_center: np.ndarray
    laplace_covariance: np.ndarray | None
    priors: tuple[Prior, ...]
    problem: Problem
    n_terms: int
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.diagnostics.converged

    @cached_property
    def quantiles(self) -> dict[str, np.ndarray]:
        """``median, lo68, hi68, lo95, hi95``: each an ``(ndim,)`` array."""
        return {k: np.percentile(self.samples, p, axis=0) for k, p in QUANTILES.items()}

    @property
    def median(self) -> np.ndarray:
        return self.quantiles["median"]

    @cached_property
    def shape(self) -> dict[str, ShapeCheck]:
        """Gaussianity and Laplace-agreement checks per parameter (see ``bayes.shape``)."""
        sd = [prior_sd(p) for p in self.priors]
        return shape_checks(self.samples, self.names, self.laplace_stderr, sd)

    @property
    def prior_dominated(self) -> tuple[str, ...]:
        """The parameters whose width the prior sets, not the data (sd > half the prior sd)."""
        return tuple(n for n, c in self.shape.items() if c.prior_dominated)

    def trust_text(self) -> str:
        """The verdict in one sentence: the chain's convergence *and* whether the data or the
        prior set the widths (a well-mixed chain over a prior-dominated posterior is no
        calibration)."""
        d = self.diagnostics
        if not d.converged:
            return f"Not to be trusted yet: {d.message.removeprefix('not to be trusted yet: ')}."
        said = d.message.removeprefix("converged: ")
        prior = self.prior_dominated
        if not prior:
            return f"The chain can be trusted: {said}; the data, not the prior, set every width."
        terms = ", ".join(prior)
        return (
            f"The chain mixed ({said}), but the prior, not the data, sets the width of "
            f"{len(prior)} of {len(self.names)} parameters ({terms}): their intervals show the "
            "prior (posterior sd above half the prior sd); the grid does not determine them. "
            "Fix them, free fewer terms or measure more poses."
        )

    @property
    def non_gaussian(self) -> dict[str, tuple[str, ...]]:
        """The parameters whose posterior is visibly non-Gaussian, with the reasons."""
        return {n: c.non_gaussian for n, c in self.shape.items() if c.non_gaussian}

    def __repr__(self) -> str:
        status = "converged" if self.converged else "NOT converged"
        return (f"Posterior({self.problem.model}, {len(self.names)} parameters, "
                f"{self.samples.shape[0]} samples, {status})")  # fmt: skip

    def _repr_html_(self) -> str:
        head = "<tr><th>parameter</th><th>median</th><th>68 %</th><th>unit</th></tr>"
        rows = "".join(
            f"<tr><td>{html.escape(n)}</td><td>{r['median']:+.4f}</td>"
            f"<td>[{r['lo68']:+.4f}, {r['hi68']:+.4f}]</td><td>{html.escape(r['unit'])}</td></tr>"
            for n, r in self.summary().items()
        )
        return f"<p>{html.escape(repr(self))}</p><table>{head}{rows}</table>"

    def summary(self) -> dict[str, dict[str, Any]]:
        """Per parameter: the quantiles, its unit, mean, sd and the Laplace stderr."""
        out = {}
        for i, name in enumerate(self.names):
            row = {k: float(v[i]) for k, v in self.quantiles.items()}
            row.update(
                unit=self.units[i],
                mean=float(np.mean(self.samples[:, i])),
                sd=float(np.std(self.samples[:, i])),
                laplace_stderr=float(self.laplace_stderr[i]),
                prior=self.priors[i].describe(),
            )
            out[name] = row
        return out

    def to_json(self) -> dict:
        """The ``posterior.json`` dict (non-finite numbers as ``null``)."""
        params = {}
        for name, row in self.summary().items():
            order = ("median", "lo68", "hi68", "lo95", "hi95", "unit")
            params[name] = {k: row[k] for k in order} | {
                k: row[k] for k in ("mean", "sd", "laplace_stderr", "prior")
            }
        return strict_json(
            {
                "parameters": params,
                "diagnostics": self.diagnostics.to_json(),
                "n_samples": int(self.samples.shape[0]),
                "shape": {n: c.to_json() for n, c in self.shape.items()},
                "non_gaussian": sorted(self.non_gaussian),
                "trust": {
                    "chain_converged": bool(self.diagnostics.converged),
                    "prior_dominated": list(self.prior_dominated),
                    "trusted": bool(self.diagnostics.converged and not self.prior_dominated),
                    "text": self.trust_text(),
                },
                "model": self.problem.model,
                "meta": self.meta,
            }
        )

    def to_arviz(self):
        """The draws as an ``arviz.InferenceData`` (needs the ``[arviz]`` extra).

        Groups: ``posterior`` (one variable per parameter, dims ``(chain, draw)``,
        burn-in excluded; emcee's chains are its walkers), ``sample_stats``
        (``lp``: the log posterior) and, when burn-in was kept, the matching
        ``warmup_posterior`` and ``warmup_sample_stats``. Each variable's attrs
        carry its ``units`` and its least-squares (Laplace) ``laplace_center`` and
        ``laplace_stderr``. ``idata.to_netcdf(path)`` writes it (``isp-jax sample
        --netcdf``). On Python 3.11 the extra installs arviz 0.2x (ArviZ 1.x needs
        Python 3.12 or later).

        Raises:
            InputError: arviz (or its netCDF writer) is not installed.
        """
        try:
            with warnings.catch_warnings():  # arviz 0.2x announces its 1.x refactor on import
                warnings.simplefilter("ignore", FutureWarning)
                import arviz as az
        except ImportError as exc:
            raise InputError(
                "Posterior.to_arviz needs arviz: pip install 'isp_jax[arviz]' "
                f"(from the checkout: pip install -e '.[arviz]'); {exc}"
            ) from None

        def by_chain(block):  # (steps, chains, ...) -> (chains, steps, ...)
            return np.swapaxes(np.asarray(block), 0, 1)

        def variables(block):
            return {name: by_chain(block[..., i]) for i, name in enumerate(self.names)}

        burn, chain, log_prob = self.n_burn, self.chain, self.log_prob
        groups = {"posterior": variables(chain[burn:]),
                  "sample_stats": {"lp": by_chain(log_prob[burn:])}}  # fmt: skip
        if burn > 0:
            groups |= {"warmup_posterior": variables(chain[:burn]),
                       "warmup_sample_stats": {"lp": by_chain(log_prob[:burn])}}  # fmt: skip
        d = self.diagnostics
        attrs = {"created_by": "isp_jax", "model": str(self.problem.model),
                 "sampler": str(d.sampler), "n_burn": int(burn),
                 "converged": int(bool(d.converged)), "message": str(d.message)}  # fmt: skip
        idata = az.from_dict(**groups, save_warmup=burn > 0, attrs=attrs)
        for group in ("posterior", "warmup_posterior"):
            if group in idata.groups():
                for i, name in enumerate(self.names):
                    idata[group][name].attrs.update(
                        units=self.units[i],
                        laplace_center=float(self.laplace_center[i]),
                        laplace_stderr=float(self.laplace_stderr[i]),
                    )
        return idata

    def predictive_residuals(self, n_draws: int = 400, seed: int = 0):
        """Compensated residuals over the grid for posterior draws.

        Returns ``(r_theta, r_pred)``, both ``(n_draws, n_residuals)`` in the
        residual unit: ``r_theta`` = observed - model(θ) for draws θ (how well
        the calibration is determined), ``r_pred`` adds Gaussian noise of the
        data's (or the sampled) sigma: the posterior predictive band for a new
        measurement, residual of the compensated gimbal.
        """
        rng = np.random.default_rng(seed)
        pick = rng.choice(
            self.samples.shape[0], size=min(n_draws, len(self.samples)), replace=False
        )
        draws = jnp.asarray(self.samples[pick])
        terms = draws[:, : self.n_terms]
        r_theta = np.asarray(jax.jit(jax.vmap(self.problem.residuals))(terms))
        sigma = np.broadcast_to(np.asarray(self.problem.sigma), r_theta.shape)
        if len(self.names) > self.n_terms:
            _, idx = channel_index(self.problem)
            sigma = np.asarray(draws[:, self.n_terms :])[:, idx]
        mask = np.asarray(self.problem.mask, dtype=bool)
        r_pred = r_theta + np.where(mask, rng.standard_normal(r_theta.shape) * sigma, 0.0)
        return r_theta, r_pred
