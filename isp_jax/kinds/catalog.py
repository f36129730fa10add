"""The one catalog of error terms: every name reports, JSON and the CLI use.

Each :class:`Term` has a name, a unit (always ``"arcsec"`` at the edges;
radians inside the library), a one-line meaning and its equation or
kinematic role. Each model kind (:mod:`isp_jax.kinds`) lists its own terms
(``ModelKind.catalog``) from the one place that describes them: kinematic terms
from :func:`isp_jax.models.chain.error_terms` (their first-order effect on the
readouts), the paper model's from :data:`isp_jax.models.paper_model.PAPER_TERMS`
and TPOINT's from :data:`isp_jax.models.tpoint.terms.TPOINT_TERMS`.
"""

from __future__ import annotations

from isp_jax.errors import InputError
from isp_jax.kinds import KINDS, get_kind
from isp_jax.kinds.base import UNIT, Term
from isp_jax.models.setups import SETUPS

__all__ = ["Term", "UNIT", "MODELS", "catalog", "term", "term_names"]

#: the names of the registered model kinds
MODELS = tuple(KINDS)


def catalog(model: str, setup="paper") -> tuple[Term, ...]:
    """The terms of ``model`` (a kind of :data:`isp_jax.kinds.KINDS`), in display order.

    ``setup`` (a name of :data:`isp_jax.models.setups.SETUPS` or a ``Setup``)
    matters only for the kinematic model.
    """
    return get_kind(model).catalog(setup)


def term_names(model: str, setup="paper") -> tuple[str, ...]:
    """The names of :func:`catalog`'s terms."""
    return tuple(t.name for t in catalog(model, setup))


def _all_terms() -> dict[str, Term]:
    found: dict[str, Term] = {}
    groups = [k.catalog(s) for k in KINDS.values() for s in SETUPS.values()]
    for group in groups:
        for t in group:
            found.setdefault(t.name, t)
    return found


def term(name: str) -> Term:
    """The catalog entry of ``name`` (any model, any built-in setup); InputError if unknown."""
    found = _all_terms()
    if name not in found:
        raise InputError(f"unknown error term {name!r}; valid terms: {sorted(found)}")
    return found[name]
