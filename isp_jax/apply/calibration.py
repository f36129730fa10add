"""The data of a calibration (:class:`Calibration`), usable without its input data.

:class:`isp_jax.apply.model.CalibrationModel` adds the verbs (predict, correct, save)
to it; the modules of those verbs work on this class, so nothing imports in a circle.

A calibration is the model kind (a name of :data:`isp_jax.kinds.KINDS`), the setup
(a :class:`~isp_jax.models.setups.Setup`; a TPOINT model has a mount instead), every
term with its value in arcsec (free and fixed), the covariance of the free terms
and, for a posterior, a thinned set of draws. It is made from a fit
(:meth:`Calibration.from_fit`), a posterior (:meth:`Calibration.from_posterior`) or
any :class:`~isp_jax.problem.Problem` at given values (:meth:`Calibration.from_problem`).
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isp_jax.apply.extent import ENVELOPE_KEY, measured_envelope
from isp_jax.apply.noise import noise_of_fit, noise_of_posterior
from isp_jax.errors import InputError
from isp_jax.kinds import KINDS, get_kind
from isp_jax.outputs import json_number

__all__ = ["Calibration", "MODEL_KINDS", "MAX_DRAWS"]

#: the names of the registered model kinds (:data:`isp_jax.kinds.KINDS`)
MODEL_KINDS = tuple(KINDS)
#: the most posterior draws a saved model keeps (thinned evenly)
MAX_DRAWS = 400


def _angles(value, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"commands: {name!r} must be angles (numbers, radians)") from None


@dataclass(frozen=True, eq=False)
class Calibration:
    """A saved calibration (module docstring). Values in arcsec, angles in radians.

    Attributes:
        kind: the model kind's name (:data:`isp_jax.kinds.KINDS`).
        setup: the kinematic chain (``Setup``); ``None`` for a TPOINT model.
        names: the free terms, in ``values`` order.
        values: their values (arcsec), ``(n_free,)``.
        fixed: the terms held fixed, name -> arcsec (zeros included).
        covariance: ``(n_free, n_free)`` covariance of the free terms (arcsec²), or None.
        draws: posterior draws of the free terms, ``(n_draws, n_free)``, or None.
        mount: ``"altaz"`` or ``"equat"`` (TPOINT models).
        latitude_rad: the site latitude (equatorial TPOINT terms).
        statistics: what the fit reported (residual variance, dof, sigma, ...).
        provenance: where the calibration came from (source, command, version).
        noise: the noise the model carries (:mod:`isp_jax.apply.noise`), or None: unknown.
    """

    kind: str
    setup: Any
    names: tuple[str, ...]
    values: np.ndarray
    fixed: dict[str, float] = field(default_factory=dict)
    covariance: np.ndarray | None = None
    draws: np.ndarray | None = None
    mount: str = "altaz"
    latitude_rad: float = 0.0
    statistics: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    noise: dict[str, Any] | None = None

    def __post_init__(self):
        if self.kind not in MODEL_KINDS:
            raise InputError(f"model kind {self.kind!r} is not one of {list(MODEL_KINDS)}")
        values = np.asarray(self.values, dtype=np.float64).reshape(-1)
        if values.shape != (len(self.names),):
            raise InputError(f"{len(self.names)} free terms but {values.size} values")
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "fixed", {k: float(v) for k, v in self.fixed.items()})
        n = len(self.names)
        if self.covariance is not None:
            cov = np.asarray(self.covariance, dtype=np.float64)
            if cov.shape != (n, n):
                raise InputError(f"covariance has shape {cov.shape}, expected ({n}, {n})")
            object.__setattr__(self, "covariance", cov)
        if self.draws is not None:
            draws = np.asarray(self.draws, dtype=np.float64)
            if draws.ndim != 2 or draws.shape[1] != n:
                raise InputError(f"draws have shape {draws.shape}, expected (k, {n})")
            object.__setattr__(self, "draws", draws)
        if self.model_kind.needs_setup and self.setup is None:
            raise InputError(f"a {self.kind} model needs its setup")

    @property
    def model_kind(self):
        """The registered :class:`~isp_jax.kinds.base.ModelKind` of :attr:`kind`."""
        return get_kind(self.kind)

    # ------------------------------------------------------------------ structure

    @property
    def commands(self) -> tuple[str, ...]:
        """The command names the model reads (grid columns ``<command>_deg``), chain order."""
        return self.model_kind.commands(self.setup, self.mount)

    @property
    def solved_commands(self) -> tuple[str, ...]:
        """The commands :meth:`correct` solves for: the last two joints'."""
        return self.commands[-2:]

    @property
    def terms(self) -> dict[str, float]:
        """Every term, free then fixed, name -> arcsec."""
        return dict(zip(self.names, map(float, self.values), strict=True)) | self.fixed

    @property
    def stderr(self) -> np.ndarray | None:
        """``sqrt(diag(covariance))`` of the free terms, or None."""
        return None if self.covariance is None else np.sqrt(np.diag(self.covariance))

    def readout_fn(self):
        """The jitted ``readout(theta, commands) -> (az, el)`` (radians; theta arcsec)."""
        fixed = tuple(self.fixed.items())
        return self.model_kind.readout_fn(
            self.setup, self.names, fixed, self.mount, self.latitude_rad
        )

    def complete(self, commands) -> dict[str, np.ndarray]:
        """All of the model's commands (radians) from ``commands`` (a mapping or a Grid).

        Commands with a default in the setup (the paper platform's ``-turntable_*``)
        may be left out; unknown names raise :class:`InputError`.
        """
        commands = getattr(commands, "commands", commands)
        unknown = sorted(set(commands) - set(self.commands))
        if unknown:
            raise InputError(
                f"unknown commands {unknown}; this model reads {', '.join(self.commands)}"
            )
        given = {k: _angles(v, k) for k, v in commands.items()}
        return self.model_kind.complete(self.setup, self.mount, given)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_problem(cls, problem, theta=None, *, covariance=None, draws=None, **kwargs):
        """The calibration of ``problem`` at ``theta`` (arcsec; default ``problem.theta0``)."""

        theta = np.asarray(problem.theta0 if theta is None else theta, dtype=np.float64)
        provenance = dict(kwargs.pop("provenance", None) or {})
        provenance.setdefault(ENVELOPE_KEY, measured_envelope(problem))
        mount = problem.info.mount or "altaz"
        latitude = problem.data.get("latitude", 0.0)
        return cls(
            kind=problem.model,
            setup=problem.setup if get_kind(problem.model).needs_setup else None,
            names=tuple(problem.names),
            values=theta,
            fixed=dict(problem.fixed),
            covariance=covariance,
            draws=draws,
            mount=mount,
            latitude_rad=float(np.asarray(latitude).reshape(-1)[0]) if np.size(latitude) else 0.0,
            provenance=provenance,
            **kwargs,
        )

    @classmethod
    def from_fit(cls, result, *, provenance=None):
        """The calibration a :class:`~isp_jax.fitting.FitResult` found."""

        problem = result.problem
        sigma = problem.info.sigma_arcsec
        if sigma is None and problem.info.mount is not None:  # a run: one sigma on the sky
            sigma = float(np.max(np.asarray(problem.sigma)))
        statistics = {
            "converged": bool(result.converged),
            "residual_variance": json_number(result.residual_variance),
            "dof": int(result.dof),
            "n_used": int(problem.n_used),
            "sigma_arcsec": sigma,
            "robust": result.robust,
            "channels": list(dict.fromkeys(np.asarray(problem.channels).tolist())),
        }
        # a sky model's standard terms without its harmonics: a refresh scales between them
        # (isp_jax.pointing.refresh.WITHOUT_HARMONICS reads them)
        key = "standard_terms_without_harmonics"
        without = ((problem.info.sky_model or {}).get("smooth") or {}).get(key)
        if without:
            statistics[key] = dict(without)
        shift = (problem.info.refresh or {}).get("harmonic_shift_arcsec")
        if shift:  # a refreshed sky model: its terms less what came with the harmonics
            values = dict(zip(problem.names, map(float, np.asarray(result.value)), strict=True))
            values |= {n: float(v) for n, v in dict(problem.fixed).items()}
            statistics[key] = {n: values[n] - d for n, d in shift.items() if n in values}
        prov = {"source": str(problem.info.source), "from": "fit"} | dict(provenance or {})
        return cls.from_problem(
            problem, result.value, covariance=result.covariance,
            statistics=statistics, provenance=prov, noise=noise_of_fit(result),
        )  # fmt: skip

    @classmethod
    def from_posterior(cls, posterior, *, max_draws: int = MAX_DRAWS, provenance=None):
        """The calibration of a :class:`~isp_jax.bayes.Posterior`: its median, covariance and
        ``max_draws`` evenly thinned draws of the free terms (noise parameters dropped)."""
        k = posterior.n_terms
        samples = np.asarray(posterior.samples)[:, :k]
        n = samples.shape[0]
        pick = np.linspace(0, n - 1, max_draws).round().astype(int) if n > max_draws else None
        draws = samples if pick is None else samples[pick]
        statistics = {
            "converged": bool(posterior.converged),
            "n_samples": int(samples.shape[0]),
            "n_draws_kept": int(draws.shape[0]),
            "sampler": str(posterior.diagnostics.sampler),
        }

        prov = {"source": str(posterior.problem.info.source), "from": "posterior"}
        cov = np.cov(samples.T).reshape(k, k)
        return cls.from_problem(
            posterior.problem, np.median(samples, axis=0), covariance=cov,
            draws=draws, statistics=statistics, provenance=prov | dict(provenance or {}),
            noise=noise_of_posterior(posterior),
        )  # fmt: skip

    # ------------------------------------------------------------------ display

    def _rows(self) -> list[tuple[str, str, str, str]]:
        err = self.stderr
        rows = [
            (n, f"{v:+.3f}", "—" if err is None else f"{err[i]:.3f}", "free")
            for i, (n, v) in enumerate(zip(self.names, self.values, strict=True))
        ]
        return rows + [(n, f"{v:+.3f}", "—", "fixed") for n, v in self.fixed.items() if v]

    def _title(self) -> str:
        where = self.setup.name if self.model_kind.needs_setup else self.mount
        band = "draws" if self.draws is not None else "covariance"
        band = band if self.covariance is not None or self.draws is not None else "no bands"
        return f"{type(self).__name__}({self.kind}, {where}, {len(self.names)} free terms, {band})"

    def __repr__(self) -> str:
        return self._title()

    def summary(self) -> str:
        """A plain-text table of the terms (arcsec): value, standard error, free or fixed."""
        lines = [self._title(), f"{'term':<22s}{'value':>12s}{'stderr':>10s}  status"]
        lines += [f"{n:<22s}{v:>12s}{e:>10s}  {s}" for n, v, e, s in self._rows()]
        zero = [n for n, v in self.fixed.items() if not v]
        if zero:
            lines.append(f"held at 0: {', '.join(zero)}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        head = "<tr><th>term</th><th>value (arcsec)</th><th>stderr</th><th></th></tr>"
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
            for row in self._rows()
        )
        return f"<p>{html.escape(self._title())}</p><table>{head}{body}</table>"
