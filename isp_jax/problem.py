"""The least-squares problem that fit, sample and the sweeps share.

A :class:`Problem` is what every model (the paper's η model, the exact
kinematic chain, TPOINT's linear terms) is turned into before inference:

- the free parameters ``theta`` are a flat float64 vector **in display units**
  (arcseconds for calibration terms), so that optimiser tolerances and
  priors act on numbers of order one to a thousand;
- ``residual_fn(theta, data)`` returns the raw residuals (observed minus
  model) in ``residual_unit`` (arcseconds), one per (channel, pose), shape
  ``(n_residuals,)``; entries that were not measured are returned as 0 and
  have ``mask == 0``;
- ``data`` is a dict pytree of arrays (never Python scalars that change per
  grid) that always holds ``data["sigma"]``, the per-residual standard
  deviation in the residual unit, and ``data["mask"]``, 1.0 where a residual
  was measured and 0.0 where not; both of shape ``(n_residuals,)``;
- ``whitened(theta) = mask * residual / sigma`` is what least squares
  minimises and what the Gaussian likelihood uses.

Because sigma and mask live in ``data``, the same functions can be
``jax.vmap``-ed over a stack of grids (``data`` with a leading batch axis).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from isp_jax.models.setups import load_setup, setup_from_dict
from isp_jax.runtime.after_import import is_traced
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit

if TYPE_CHECKING:
    from jax import Array

__all__ = ["Problem", "ProblemInfo"]


@dataclass(frozen=True, eq=False)
class ProblemInfo:
    """What a problem says of itself beyond its arrays: where it came from, how it was built
    and what term selection, rejection and refreshes decided. Written by the builders
    (:mod:`isp_jax.kinds`), :mod:`isp_jax.pointing.refresh` and :mod:`isp_jax.selection`;
    read by the fit's JSON, the reports, the verdict and the saved calibration.

    Attributes:
        source: the file the data came from (or a description).
        setup: the setup's name (a run: its mount's).
        setup_definition: the setup as a dict (:meth:`Setup.to_dict`), for a grid.
        mount: the mount of a pointing run (``"altaz"``, ``"equat"``); None for a grid.
        sigma_arcsec: a grid's readout noise per channel (arcsec), as given.
        units: each catalog term's unit (a grid's problem: all of the kind's terms).
        pose_index, lines: per residual, its pose and the pose's file line (a grid).
        readout_arcsec: per residual, the measured readout (arcsec; 0 where not measured).
        eta_arcsec: per residual, eq. 34's η of the pose (the paper's commands), else None.
        default_free: whether the free set is the kind's default.
        dropped_terms: the default candidates left out, each a ``DroppedTerm`` JSON
            (:mod:`isp_jax.information.identifiability`), judged by the verdict.
        term_order: the TPOINT terms in the order given (reports list them so).
        pure_error: a grid's repeated readings' scatter (:func:`isp_jax.kinds.grid.pure_error`).
        sigma_from_grid: the noise is a grid's own σ columns.
        sigma_stated: the noise was stated (argument or σ columns), not estimated.
        refresh: a refreshed model's terms and prior (:mod:`isp_jax.pointing.refresh`).
        selection: ``--terms stepwise``'s selection (``fit.json`` ``"selection"``).
        sky_model: the ``--terms`` method's plan (``fit.json`` ``"sky_model"``).
        rejected: the stars rejected at ``k_sigma`` (``fit.json`` ``"rejected"``).
        verdict_reasons: reasons a fit is not to be trusted, found before the verdict.
    """

    source: str | None = None
    setup: str | None = None
    setup_definition: dict | None = None
    mount: str | None = None
    sigma_arcsec: dict | None = None
    units: dict | None = None
    pose_index: np.ndarray | None = None
    lines: np.ndarray | None = None
    readout_arcsec: np.ndarray | None = None
    eta_arcsec: np.ndarray | None = None
    default_free: bool = False
    dropped_terms: tuple[dict, ...] = ()
    term_order: tuple[str, ...] | None = None
    pure_error: dict | None = None
    sigma_from_grid: bool = False
    sigma_stated: bool = False
    refresh: dict | None = None
    selection: dict | None = None
    sky_model: dict | None = None
    rejected: dict | None = None
    verdict_reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class Problem:
    """A weighted least-squares problem over named parameters.

    Attributes:
        names: free parameter names (catalog names), in ``theta`` order.
        units: display unit of each free parameter (``"arcsec"``).
        residual_fn: ``(theta, data) -> residuals`` as described above;
            pure and jittable.
        data: dict pytree passed to ``residual_fn``, with ``"sigma"`` and
            ``"mask"`` (see the module docstring).
        channels: the channel name of each residual (``"az"``, ``"el"``, ...),
            a numpy array of str used by reports.
        theta0: starting point (display units).
        fixed: values of the terms that are held fixed, by name (display units).
        model: the model's name (``"kinematic"``, ``"paper"``, ``"tpoint"``).
        info: what the problem says of itself (:class:`ProblemInfo`: setup, source, ...).
        array_api: ``residual_fn`` is written for numpy and ``jax.numpy`` alike (the array
            namespace of its inputs, :func:`isp_jax.runtime.after_import.array_namespace`):
            concrete arguments are evaluated with numpy, without JAX (TPOINT's terms).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    residual_fn: Callable[[Array, Any], Array]
    data: dict[str, Any]
    channels: np.ndarray
    theta0: Array
    model: str
    fixed: dict[str, float] = field(default_factory=dict)
    residual_unit: str = "arcsec"
    info: ProblemInfo = field(default_factory=ProblemInfo)
    array_api: bool = False

    @property
    def n_params(self) -> int:
        return len(self.names)

    @property
    def sigma(self) -> Array:
        return self.data["sigma"]

    @property
    def mask(self) -> Array:
        return self.data["mask"]

    @property
    def n_used(self) -> int:
        """Number of measured residuals (mask == 1)."""
        return int(np.sum(np.asarray(self.mask)))

    def residuals(self, theta: Array, data: dict[str, Any] | None = None) -> Array:
        """Raw residuals (observed minus model), masked entries 0. Pure; vmappable.

        Called with concrete arrays it runs one program compiled once per residual
        function (no operation-by-operation dispatch), or numpy (:attr:`array_api`); under
        a trace it is inlined."""
        data = self.data if data is None else data
        if self.array_api and not is_traced(theta, *data.values()):
            plain = {k: np.asarray(v) for k, v in data.items()}
            return plain["mask"] * self.residual_fn(np.asarray(theta, np.float64), plain)
        return _masked_residuals(self.residual_fn)(theta, data)

    def whitened(self, theta: Array, data: dict[str, Any] | None = None) -> Array:
        """``mask * residual / sigma``: what least squares minimises. Pure; vmappable."""
        data = self.data if data is None else data
        return self.residuals(theta, data) / data["sigma"]

    @property
    def setup(self):
        """The kinematic :class:`~isp_jax.models.setups.Setup` of the problem, or None."""
        definition = self.info.setup_definition
        if definition is not None:
            return setup_from_dict(definition, source=self.info.setup or "<problem>")
        return load_setup(self.info.setup) if self.info.setup else None

    def with_info(self, **changes) -> Problem:
        """The same problem with some of :attr:`info`'s fields changed."""
        return replace(self, info=replace(self.info, **changes))

    def with_data(self, data: dict[str, Any]) -> Problem:
        """The same problem on other data of the same structure (e.g. a simulated grid)."""
        missing = {"sigma", "mask"} - set(data)
        if missing:
            raise ValueError(
                f"Problem data must hold 'sigma' and 'mask'; missing {sorted(missing)}"
            )
        return replace(self, data=data)


@bounded_cache(256)  # as many as the residual functions kept (isp_jax.kinds.base)
def _masked_residuals(residual_fn):
    """``mask * residual_fn``, compiled once per residual function (the runtime layer's
    :func:`~isp_jax.runtime.compile_options.small_program_jit`)."""

    return small_program_jit(lambda theta, data: data["mask"] * residual_fn(theta, data))
