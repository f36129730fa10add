"""The model kinds and their one registry, :data:`KINDS`.

A model kind (:class:`~isp_jax.kinds.base.ModelKind`) is one module of this package:
``kinematic`` (the exact chain of a setup, with the mounts ``altaz`` and ``equat`` of
pointing runs), ``paper`` (eq. 34) and ``tpoint`` (TPOINT's terms). Outside this
package no code compares a model or mount name: it asks the kind
(:func:`get_kind`) or the mount (:func:`~isp_jax.kinds.base.mount_of`).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

from isp_jax.errors import InputError
from isp_jax.kinds.base import MOUNTS, ModelKind, Mount, mount_of

__all__ = ["KINDS", "ModelKind", "Mount", "MOUNTS", "mount_of", "get_kind", "kinds_for",
           "fits", "default_kind"]  # fmt: skip

#: name -> the module of the kind (its ``KIND``), in the order the command line lists them
_MODULES = {
    "kinematic": "isp_jax.kinds.kinematic",
    "paper": "isp_jax.kinds.paper",
    "tpoint": "isp_jax.kinds.tpoint",
}


class _Kinds(Mapping):
    """name -> kind, each kind's module imported when that kind is first asked for: a
    TPOINT run's fit never loads the kinematic chain or the grids' problems."""

    def __getitem__(self, name: str) -> ModelKind:
        return importlib.import_module(_MODULES[name]).KIND

    def __iter__(self) -> Iterator[str]:
        return iter(_MODULES)

    def __len__(self) -> int:
        return len(_MODULES)

    def __repr__(self) -> str:
        return f"KINDS({', '.join(self)})"


#: name -> kind, in the order the command line lists them
KINDS: Mapping[str, ModelKind] = _Kinds()


def get_kind(name) -> ModelKind:
    """The registered kind called ``name`` (or ``name`` itself when it is a kind)."""
    if isinstance(name, ModelKind):
        return name
    if not isinstance(name, str) or name not in KINDS:
        raise InputError(f"model={name!r} is not one of {list(KINDS)}")
    return KINDS[name]


def fits(name, what: str) -> bool:
    """Whether ``name`` is a registered kind that fits a ``"grid"`` or a ``"run"`` (only
    that kind is loaded)."""
    return isinstance(name, str) and name in KINDS and KINDS[name].accepts(what)


def kinds_for(what: str) -> tuple[str, ...]:
    """The names of the kinds that fit a ``"grid"`` or a ``"run"`` (every kind loaded)."""
    return tuple(n for n, k in KINDS.items() if k.accepts(what))


def default_kind(what: str) -> ModelKind:
    """The kind fitted when none is named: ``kinematic`` for a ``"grid"``, ``tpoint`` for
    a ``"run"``."""
    return KINDS[_DEFAULTS[what]]


_DEFAULTS = {"grid": "kinematic", "run": "tpoint"}
