"""Settings made when JAX is first imported, so that ``import isp_jax`` does not import it.

Importing JAX is most of the start of a short command (and of ``isp-jax --help``), and
much of the package (reading runs, the CLI's parsers, the figures) needs no JAX. The
package's JAX settings (float64, :mod:`isp_jax._float64`; the compile caches,
:mod:`isp_jax.runtime.persistent`) are therefore made by :func:`after_import` at the
moment ``jax`` is imported, by any module, the user's included; at once when it is
imported already. A program of JAX therefore never runs without them.

The mechanism is Python's own (PEP 451): a finder placed first on :data:`sys.meta_path`
finds ``jax``'s module spec as the other finders would, and wraps its loader so that the
settings run right after the module's code has run. It removes itself at that import.

:func:`array_namespace` is the other half of the same policy: the array module of some
inputs, ``jax.numpy`` only when one of them is a JAX array or trace, so that code written
once for both (the TPOINT terms, the residuals of a linear model) runs on numpy without
importing JAX when nothing handed to it came from JAX.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

__all__ = ["after_import", "array_namespace", "is_traced"]

#: module name -> the settings still to run when it is imported
_PENDING: dict[str, list[Callable[[], None]]] = {}
_LOCK = threading.Lock()


def after_import(module: str, setting: Callable[[], None]) -> None:
    """Run ``setting()`` right after the top-level module ``module`` is imported (now,
    when it is imported already). Settings run in the order given."""
    with _LOCK:
        if module not in sys.modules:
            if not _PENDING:
                sys.meta_path.insert(0, _FINDER)
            _PENDING.setdefault(module, []).append(setting)
            return
    setting()


def array_namespace(*arrays):
    """``jax.numpy`` when any of ``arrays`` is a JAX array or trace, else ``numpy``.

    Without JAX imported no input can be one of its arrays, so nothing is imported for
    numpy inputs (a trace is an instance of ``jax.Array`` too)."""
    jax = sys.modules.get("jax")
    if jax is not None and any(isinstance(a, jax.Array) for a in arrays):
        import jax.numpy as jnp

        return jnp
    import numpy as np

    return np


def is_traced(*values) -> bool:
    """Whether any of ``values`` is a JAX trace (False without JAX imported)."""
    jax = sys.modules.get("jax")
    return jax is not None and any(isinstance(v, jax.core.Tracer) for v in values)


class _Loader:
    """The module's own loader, then its pending settings (the loader protocol, PEP 451:
    not a subclass of ``importlib.abc.Loader``, whose import loads ``importlib.resources``)."""

    def __init__(self, loader, name: str):
        self._loader, self._name = loader, name

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        with _LOCK:
            settings = _PENDING.pop(self._name, [])
            if not _PENDING and _FINDER in sys.meta_path:
                sys.meta_path.remove(_FINDER)
        for setting in settings:
            setting()

    def __getattr__(self, name):  # resources, get_source, ...: the module's own loader's
        return getattr(self._loader, name)


class _Finder:
    """Finds a pending module's spec by the other finders and wraps its loader (the
    meta path finder protocol: ``find_spec``)."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in _PENDING:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _Loader(spec.loader, fullname)
                return spec
        return None


_FINDER = _Finder()
