"""Programs kept across processes: :func:`kept_program`, the one way the package compiles a
program that a later process may load instead of tracing it again.

A kept program is the StableHLO of a jitted program (:mod:`jax.export`, serialised by its
public ``serialize``), stored in ``exported/`` of the cache folder
(:mod:`isp_jax.runtime.persistent`), so a second process skips tracing and lowering,
which JAX's compilation cache does not. An entry is keyed by a stable string naming what
was traced (the program's factory and the stable text of its settings: a residual
function's module, name and closure, a model's structure), the argument shapes and
dtypes, the versions of jax, jaxlib, equinox, lineax and optimistix, the float64 flag and
a hash of this package's source, so an edit or an upgrade invalidates it. A missing,
stale or unreadable entry falls back to tracing (and is rewritten). A program that cannot
be exported, or an entry that cannot be written, is traced as usual with a
:class:`KeptProgramWarning`.

Beside them, :func:`kept_value` keeps a small JSON value computed from exact inputs (in
``exported/values/``): the default free set of a pose plan, which depends on the poses,
the mask, σ and the setup but not on the readouts, so a re-measured plan skips its
Jacobian.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import re
import warnings
from pathlib import Path

from isp_jax.runtime.caches import BoundedDict, bounded_cache
from isp_jax.runtime.compile_options import small_program_jit

__all__ = [
    "KeptProgramWarning",
    "kept_program",
    "kept_value",
    "enable_program_cache",
    "disable_program_cache",
    "exported_program",
    "stable_key",
    "stable_text",
]


def _info(message: str, *args) -> None:
    """``message`` logged at INFO (logging loaded here: only an entry rebuilt says anything)."""
    import logging

    logging.getLogger(__name__).info(message, *args)


#: the folder of exported programs while they are kept, else None
_PROGRAMS: list[Path | None] = [None]
#: bumped when the entry layout changes
_FORMAT = 2
#: programs already loaded in this process, by the signature of their calls
_LOADED = BoundedDict(64)


class KeptProgramWarning(RuntimeWarning):
    """A program could not be exported or stored: it is traced in every process."""


def enable_program_cache(folder) -> None:
    """Keep exported programs in ``folder`` (what :func:`isp_jax.enable_compile_cache`
    does beside JAX's cache; tests use it alone). The programs loaded in this process stay
    loaded when the folder is the one already in use (every ``calibrate`` turns it on)."""
    if _PROGRAMS[0] == Path(folder):
        return
    _PROGRAMS[0] = Path(folder)
    _LOADED.cache_clear()


def disable_program_cache() -> None:
    """Stop using exported programs in this process (JAX's compilation cache stays as set)."""
    _PROGRAMS[0] = None
    _LOADED.cache_clear()


@bounded_cache(1)
def _versions() -> str:
    """The versions of the packages whose code an exported program holds."""
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for name in ("jax", "jaxlib", "equinox", "lineax", "optimistix"):
        try:
            out.append(f"{name}={version(name)}")
        except PackageNotFoundError:
            out.append(f"{name}=none")
    return ",".join(out)


@bounded_cache(1)
def _source_hash() -> str:
    """SHA-256 over this package's Python sources and setup files (the code version)."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted([*root.rglob("*.py"), *root.rglob("*.toml")]):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def stable_text(value) -> str | None:
    """A stable text of a value that selects a traced program (names, numbers, tuples, a
    setup's definition, a function of this package: :func:`stable_key`), or None."""
    if value is None or isinstance(value, bool | int | float | str):
        return repr(value)
    if isinstance(value, tuple | list):
        parts = [stable_text(v) for v in value]
        return None if None in parts else "(" + ",".join(parts) + ")"
    to_dict = getattr(value, "to_dict", None)
    if callable(to_dict) and dataclasses.is_dataclass(value):
        return f"{type(value).__qualname__}{to_dict()!r}"
    if callable(value):
        return stable_key(value)
    return None


def stable_key(fn) -> str | None:
    """The identity of a function of this package as a stable string, or None.

    ``module.qualname`` and, for a closure, the stable text of every closure value (names,
    channels, a setup's definition, functions of this package). None for a function
    outside ``isp_jax``, or one closing over anything without a stable text (an array):
    those are traced.
    """
    inner = getattr(fn, "__wrapped__", fn)
    module = getattr(inner, "__module__", "") or ""
    qualname = getattr(inner, "__qualname__", "")
    code = getattr(inner, "__code__", None)
    if not module.startswith("isp_jax.") or not qualname:
        return None
    if code is None or "<locals>" not in qualname:
        return f"{module}.{qualname}"  # module-level code: covered by the source hash
    cells = []
    for name, cell in zip(code.co_freevars, inner.__closure__ or (), strict=True):
        text = stable_text(cell.cell_contents)
        if text is None:
            return None
        cells.append(f"{name}={text}")
    return f"{module}.{qualname}[{';'.join(cells)}]"


def _avals(args) -> str:
    import jax

    leaves, tree = jax.tree.flatten(args)
    shapes = ",".join(f"{jax.numpy.shape(x)}:{jax.numpy.result_type(x)}" for x in leaves)
    return f"{tree}|{shapes}"


def _export(jitted, args):
    """``jax.export`` of ``jitted`` at ``args``; same-machine use, so LAPACK calls allowed."""
    import jax

    allowed: set[str] = set()
    for _ in range(8):
        checks = [jax.export.DisabledSafetyCheck.custom_call(n) for n in sorted(allowed)]
        try:
            return jax.export.export(jitted, disabled_checks=checks)(*args)
        except ValueError as exc:
            new = set(re.findall(r"custom_call @(\w+)", str(exc))) - allowed
            if not new:
                raise
            allowed |= new
    raise ValueError("too many custom calls to export")


def _atomic_write(path: Path, data: bytes) -> None:
    """``data`` written to ``path`` by the package's one atomic write."""
    # here, not at the top: there it would load outputs.py on every `import isp_jax`
    from isp_jax.outputs import atomic_file

    with atomic_file(path, "wb") as handle:
        handle.write(data)


def _read(path: Path, key: str):
    """The exported program stored under ``key`` at ``path``, or None (missing, stale, corrupt)."""
    import pickle

    import jax

    try:
        with path.open("rb") as handle:
            payload = pickle.load(handle)
    except FileNotFoundError:
        return None
    except OSError as exc:  # a folder that cannot be read: traced, and the write will say
        _info("kept program %s not readable (%s)", path.name, exc)
        return None
    except Exception as exc:  # noqa: BLE001  an unreadable entry is rebuilt, never an error
        _info("kept program %s unreadable (%s): rebuilt", path.name, exc)
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    if isinstance(payload, dict) and payload.get("key") == key:
        try:
            return jax.export.deserialize(bytearray(payload["exported"]))
        except Exception as exc:  # noqa: BLE001  written by another version: rebuilt
            _info("kept program %s not deserialised (%s): rebuilt", path.name, exc)
    return None


def exported_program(name: str, fn_key: str | None, make, args):
    """A jitted call of the exported program ``make()`` at ``args``, kept across processes.

    ``name`` names the program, ``fn_key`` what it was built from (:func:`stable_key`),
    ``make()`` returns the traceable function (its outputs plain arrays). None when
    programs are not kept, when there is no stable key, under a trace, and (with a
    :class:`KeptProgramWarning`) when exporting fails: the caller jits ``make()`` itself.
    """
    folder = _PROGRAMS[0]
    if folder is None or fn_key is None:
        return None
    import jax

    leaves, structure = jax.tree.flatten(args)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None  # under a trace (jit, vmap, grad): the caller's own jit composes
    # a call's signature, cheap to form: the full key is written out once per signature
    avals = tuple((getattr(x, "shape", None), getattr(x, "dtype", type(x))) for x in leaves)
    signature = (name, fn_key, structure, jax.config.jax_enable_x64, avals)
    if signature in _LOADED:
        return _LOADED[signature]

    key = "\n".join((
        f"format={_FORMAT}", f"versions={_versions()}", f"source={_source_hash()}",
        f"x64={jax.config.jax_enable_x64}", f"backend={jax.default_backend()}",
        f"program={name}", f"function={fn_key}", f"args={_avals(args)}",
    ))  # fmt: skip
    path = folder / (hashlib.sha256(key.encode()).hexdigest() + ".pkl")
    exported = _read(path, key)
    if exported is None:
        try:
            exported = _export(jax.jit(make()), args)
        except Exception as exc:  # noqa: BLE001  what cannot be exported is traced as before
            warnings.warn(
                f"isp_jax: program {name!r} cannot be exported ({type(exc).__name__}: {exc});"
                " it is traced in every process",
                KeptProgramWarning,
                stacklevel=3,
            )
            return None
        try:  # the VJP is not serialised (vjp_order=0): no caller differentiates this call
            import pickle

            blob = bytes(exported.serialize())
            _atomic_write(path, pickle.dumps({"key": key, "exported": blob}))
        except Exception as exc:  # noqa: BLE001  the program runs; only keeping it failed
            warnings.warn(
                f"isp_jax: program {name!r} not kept in {str(folder)!r} "
                f"({type(exc).__name__}: {exc})",
                KeptProgramWarning,
                stacklevel=3,
            )
    _LOADED[signature] = small_program_jit(exported.call)
    return _LOADED[signature]


def kept_program(name: str, *, maxsize: int = 64, plain=None):
    """Decorator of a factory of traceable functions, ``factory(*settings) -> fn``: the
    decorated ``factory(*settings)`` returns ``fn`` compiled (:func:`small_program_jit`),
    made once per settings (at most ``maxsize`` kept, :func:`bounded_cache`) and traced
    only when first called.

    Called with concrete arrays while programs are kept (:mod:`isp_jax.runtime.persistent`)
    and with settings of a stable text (:func:`stable_text`), it runs as its exported
    program instead: traced once per machine, the same StableHLO. ``plain`` is a pair
    ``(to_arrays, from_arrays)`` for a function whose outputs are not all arrays:
    ``to_arrays(fn)`` is what is exported and ``from_arrays(outputs)`` is returned.
    """

    def decorate(factory):
        where = f"{factory.__module__}.{factory.__qualname__}"

        @bounded_cache(maxsize)
        @functools.wraps(factory)
        def program(*settings):
            texts = [stable_text(s) for s in settings]
            fn_key = None if None in texts else f"{where}({','.join(texts)})"
            traced: list = []

            def exportable():
                fn = factory(*settings)
                return fn if plain is None else plain[0](fn)

            def run(*args):
                kept = exported_program(name, fn_key, exportable, args)
                if kept is not None:
                    out = kept(*args)
                    return out if plain is None else plain[1](out)
                if not traced:
                    traced.append(small_program_jit(factory(*settings)))
                return traced[0](*args)

            return run

        return program

    return decorate


def kept_value(name: str, parts, compute):
    """``compute()`` (a JSON value), kept across processes under the SHA-256 of ``name``,
    the byte strings or texts ``parts`` (its exact inputs), the package versions and the
    source hash; ``compute()`` itself when programs are not kept. A missing or unreadable
    entry is computed (and rewritten); one that cannot be written gives a
    :class:`KeptProgramWarning`."""
    folder = _PROGRAMS[0]
    if folder is None:
        return compute()
    digest = hashlib.sha256()
    for part in (f"format={_FORMAT}", _versions(), _source_hash(), name, *parts):
        digest.update(part if isinstance(part, bytes) else str(part).encode())
        digest.update(b"\0")
    path = folder / "values" / (digest.hexdigest() + ".json")
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
        if payload.get("name") == name:
            return payload["value"]
    except FileNotFoundError:
        pass
    except (OSError, ValueError, AttributeError, KeyError) as exc:
        _info("kept value %s unreadable (%s): computed again", path.name, exc)
    value = compute()
    try:
        _atomic_write(path, json.dumps({"name": name, "value": value}).encode())
    except (OSError, TypeError, ValueError) as exc:
        warnings.warn(
            f"isp_jax: value {name!r} not kept in {str(folder)!r} ({type(exc).__name__}: {exc})",
            KeptProgramWarning,
            stacklevel=2,
        )
    return value
