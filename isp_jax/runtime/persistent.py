"""The caches kept across processes, on by default: JAX's persistent compilation cache and
this package's exported programs (:mod:`isp_jax.runtime.kept`), in one folder.

The folder is ``$ISP_JAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/isp_jax/jax`` (the XDG base
directory convention: ``~/.cache`` when that variable is unset or relative). ``import isp_jax``
turns both caches on there (:func:`enable_default_cache`) when the folder can be created
and written, so that a second Python process, like a second ``isp-jax`` run, loads its
compiled programs instead of compiling them. The switch:

- ``ISP_JAX_CACHE_DIR=off`` (or ``0``, ``no``, empty) in the environment: neither is used;
- :func:`enable_compile_cache` (``isp_jax.enable_compile_cache(folder)``) and
  :func:`disable_compile_cache` from Python, at any time.

The compilation cache is JAX's global setting (``jax_compilation_cache_dir``): a folder
the user set before importing isp_jax is kept, and the package's other programs are
cached there too. Its thresholds are lowered to zero, since by default JAX skips the
short compiles that most of this package's programs are. A folder set explicitly that
cannot be written gives a warning (the default folder is skipped silently).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

__all__ = [
    "CACHE_ENV",
    "cache_folder",
    "enable_default_cache",
    "enable_compile_cache",
    "disable_compile_cache",
]

#: the environment variable naming the folder (``off`` turns the caches off)
CACHE_ENV = "ISP_JAX_CACHE_DIR"
_OFF = ("", "off", "0", "no", "false")


def cache_folder() -> Path | None:
    """The folder the environment asks for (``$ISP_JAX_CACHE_DIR``, else under the user's
    cache folder ``$XDG_CACHE_HOME``), or None when it says ``off``."""
    folder = os.environ.get(CACHE_ENV)
    if folder is None:
        # XDG: a relative $XDG_CACHE_HOME is invalid and is ignored
        xdg = os.environ.get("XDG_CACHE_HOME", "")
        base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"
        return base / "isp_jax" / "jax"
    return None if folder.strip().lower() in _OFF else Path(folder).expanduser()


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def enable_default_cache() -> Path | None:
    """What ``import isp_jax`` does: both caches on in :func:`cache_folder` unless it is
    ``off`` or cannot be written, and unless the user already chose JAX's cache folder
    (then the exported programs go beside it). The folder used, or None."""
    import jax

    folder = cache_folder()
    if folder is None:
        return None
    chosen = jax.config.jax_compilation_cache_dir
    if chosen:
        folder = Path(chosen)
    if not _writable(folder):
        if CACHE_ENV in os.environ or chosen:
            warnings.warn(
                f"isp_jax: the compile cache folder {str(folder)!r} cannot be written; "
                f"every process compiles its programs again (set {CACHE_ENV}=off to "
                "silence this)",
                RuntimeWarning,
                stacklevel=2,
            )
        return None
    return enable_compile_cache(folder)


def enable_compile_cache(folder=None, *, programs: bool = True) -> Path | None:
    """Keep compiled programs in ``folder`` (default :func:`cache_folder`) from now on;
    returns it, or None when ``folder`` is None and the environment says ``off``.

    JAX's persistent compilation cache is pointed there (its thresholds at zero), and,
    with ``programs``, this package's exported programs go to ``folder/exported``.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    from isp_jax.runtime import kept  # lazy: with JAX, whose programs it keeps

    folder = cache_folder() if folder is None else Path(folder)
    if folder is None:
        return None
    if jax.config.jax_compilation_cache_dir != str(folder):
        jax.config.update("jax_compilation_cache_dir", str(folder))
        compilation_cache.reset_cache()  # a folder set after the first compile takes effect
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if programs:
        kept.enable_program_cache(folder / "exported")
    else:
        kept.disable_program_cache()
    return folder


def disable_compile_cache() -> None:
    """Stop both caches in this process (their files stay): every program is traced and
    compiled again in each new process."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    from isp_jax.runtime import kept  # lazy: with JAX, whose programs it keeps

    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    kept.disable_program_cache()
