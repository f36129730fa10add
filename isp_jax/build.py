"""Turn a measured grid (or a pointing run) and a model into a :class:`Problem`.

The model is a registered kind (:data:`isp_jax.kinds.KINDS`): the kind builds the
problem from its one forward model. The residual layout of a grid is
:mod:`isp_jax.kinds.grid`'s, that of a pointing run
:func:`isp_jax.kinds.run.run_problem`'s. Default free sets (``free=None``) are
each kind's (:mod:`isp_jax.kinds.kinematic`, :mod:`isp_jax.kinds.paper`,
:mod:`isp_jax.kinds.tpoint`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from isp_jax.errors import InputError
from isp_jax.io.source import is_source
from isp_jax.kinds import fits, get_kind, kinds_for
from isp_jax.problem import Problem
from isp_jax.units import ARCSEC

__all__ = ["build_problem", "default_free", "default_free_choice", "kinematic_candidates",
           "ARCSEC"]  # fmt: skip


def kinematic_candidates(setup) -> tuple[str, ...]:
    """The kinematic kind's candidate free terms of ``setup``
    (:func:`isp_jax.kinds.kinematic.kinematic_candidates`)."""
    # lazy: the kinematic kind loads with a grid's work (a pointing run's problem needs none)
    from isp_jax.kinds.kinematic import kinematic_candidates as candidates

    return candidates(setup)


def default_free(grid, *, model="kinematic", setup="paper", fixed=None, sigma_arcsec=None):
    """The default free set of ``model`` for ``grid`` (the kind's module docstring)."""
    return get_kind(model).default_free(grid, setup, fixed, sigma_arcsec)


def default_free_choice(grid, *, model="kinematic", setup="paper", fixed=None, sigma_arcsec=None):
    """``(free, dropped)``: the default free set and the candidates the grid cannot separate
    (:meth:`isp_jax.kinds.base.ModelKind.default_free_choice`); ``Problem.info.dropped_terms``
    carries the dropped ones' JSON, which the verdict judges."""
    return get_kind(model).default_free_choice(grid, setup, fixed, sigma_arcsec)


def build_problem(
    source,
    *,
    model: str = "kinematic",
    setup="paper",
    free: Sequence[str] | str | None = None,
    fixed: Mapping[str, float] | None = None,
    sigma_arcsec: float | Mapping[str, float] | None = None,
) -> Problem:
    """The least-squares :class:`Problem` of ``source`` under ``model``.

    Args:
        source: a :class:`isp_jax.data.Grid` or a ``PointingRun``.
        model: a kind of :data:`isp_jax.kinds.KINDS`: ``"kinematic"`` (exact chain of
            ``setup``; a run: its mount's chain), ``"paper"`` (η + gimbal terms, grids) or
            ``"tpoint"`` (TPOINT's terms, runs).
        setup: a built-in setup name, a setup TOML file or a ``Setup`` (kinematic model;
            the grid's commands must be the setup's).
        free: the terms to fit (names, or one comma-separated string); ``None``
            gives the kind's documented default set.
        fixed: terms held at given values, name -> arcsec.
        sigma_arcsec: the readout noise, one number or ``{"az": .., "el": ..}``
            (arcsec; default 1). It sets the weights; the fit scales standard
            errors by the residual variance.

    Raises:
        InputError: unknown model, setup or term names (the message lists the
            valid ones), a term both free and fixed, or fewer usable readouts
            than free terms.
    """
    if not is_source(source):
        raise InputError(f"source must be a Grid or a PointingRun, got {type(source).__name__}")
    what = source.source_kind
    kind = get_kind(model) if fits(model, what) else None
    if kind is None:
        where = "a grid" if what == "grid" else "a pointing run"
        raise InputError(f"model={model!r} is not one of {list(kinds_for(what))} for {where}")
    return kind.problem(source, setup, free, fixed, sigma_arcsec)
