"""Outputs that never lose a result: atomic files and result folders replaced whole.

Files: :func:`atomic_file` is the one atomic write of the package (a temporary
file in the same folder, then a rename; mode 0644); :func:`atomic_write_text` and
:func:`atomic_write_json` use it. A symbolic link is followed (its target is
replaced, the link stays); a device, pipe or socket (``/dev/stdout``) is refused,
never replaced by a regular file. :func:`check_output_file` refuses such a name
before any work, and also an existing folder and a file the command reads.

Result folders (every command that writes ``--out DIR``: fit, sample, sweep,
design, apply) go through :func:`staged_output_dir`:

1. :func:`check_output_dir` first: ``DIR`` must be a folder that is missing,
   empty, or a previous result (it holds a valid manifest ``isp-jax.json``, with
   command, version and file list, and no file that the manifest does not list),
   and its parent writable; it must not be the empty name, the current folder
   (or one above it) nor hold a file the command reads (:data:`current_inputs`).
   A symbolic link is followed: the result replaces its target. Anything else is
   an :class:`~isp_jax.errors.InputError` with nothing touched, so a typo cannot
   wipe a user's folder. Commands call it before any work too.
2. The command writes a complete sibling ``.DIR.isp-jax-new-<pid>-<random>``.
3. The manifest (command, version, files, time) is written into it last,
   atomically.
4. The swap: ``DIR -> .DIR.isp-jax-old-<pid>-<random>`` (rename),
   ``new -> DIR`` (rename), then the old one is deleted. ``DIR`` is at every
   moment entirely the previous result or entirely the new one; it is missing
   only between the two renames, and then the previous result is intact in
   the ``-old-`` sibling.

The manifest holds each file's SHA-256, so a file edited since isp-jax wrote it
(a user's notes added to ``report.md``) counts as the user's: the folder is not
replaced. A folder inside the result that holds none of the listed files (a user's
empty folder) is the user's too. At the swap the previous result is checked again:
a file that appeared in it while the command ran keeps it in place (InputError,
nothing replaced), and the previous result is deleted file by file (only the files
its manifest lists, with their hashes), never by ``rmtree``.

Recovery (:func:`recover`, run by step 1): a ``-new-`` sibling left by a
process that is no longer running (killed while writing) is deleted when it is
isp-jax's (it holds the stage mark :data:`STAGE_MARK` or a manifest; a user's folder
that happens to have such a name is left alone); an ``-old-`` sibling holding a
manifest is renamed back to ``DIR`` when ``DIR`` is missing (a crash between the two
renames) and deleted file by file otherwise (a crash before the delete).

Single files (``--out FILE`` of simulate, predict, correct, validate, compare): the
file the command names in :data:`current_output_file` is written with a stamp (a
first line ``# isp-jax-output: COMMAND VERSION sha256 HEX`` for text, an
``"isp_jax_output"`` entry for JSON) holding the hash of the rest, and
:func:`check_output_file` replaces an existing file only when it is empty or stamped
and unchanged (:func:`written_by_isp_jax`): a user's file of that name, or one edited
since, is refused.

Long names: the hidden siblings and temporaries are named from :func:`short_name`, a
shortened name (with a hash of the whole) when ``NAME`` would not fit the file
system's 255 bytes once tagged.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from isp_jax._version import __version__
from isp_jax.errors import InputError

__all__ = [
    "atomic_file",
    "atomic_write_text",
    "atomic_write_json",
    "staged_output_dir",
    "check_output_dir",
    "check_output_file",
    "recover",
    "is_result_dir",
    "sibling",
    "short_name",
    "current_command",
    "current_inputs",
    "read_manifest",
    "written_by_isp_jax",
    "current_output_file",
    "results_written",
    "MANIFEST",
    "STAGE_MARK",
]

#: the manifest file of every result folder
MANIFEST = "isp-jax.json"

#: the command writing results (the CLI sets it; library callers get ``"api"``)
current_command: contextvars.ContextVar[str] = contextvars.ContextVar(
    "isp_jax_command", default="api"
)

#: the files the running command reads (the CLI sets them): an output must not replace them
current_inputs: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar(
    "isp_jax_inputs", default=()
)

#: the file a command writes as its ``--out FILE`` (the CLI sets it): written stamped
current_output_file: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "isp_jax_output_file", default=None
)

#: the result this command has written (a folder swapped in, its ``--out FILE``), or None:
#: what the CLI names when printing the summary fails afterwards (``> /dev/full``)
results_written: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "isp_jax_results_written", default=None
)

#: the mark of a stage being written (removed before the swap): what makes it isp-jax's
STAGE_MARK = ".isp-jax-stage"

#: the stamp of a single output file: the first line of a text file, an entry of a JSON one
_STAMP_LINE = "# isp-jax-output: "
_STAMP_KEY = "isp_jax_output"

_NEW, _OLD = "new", "old"

#: names longer than this are shortened in hidden siblings (255 bytes minus the tags)
_MAX_STEM = 180


def short_name(name: str) -> str:
    """``name``, or for a long one its first characters and a hash of the whole: what the
    hidden siblings and temporaries of ``name`` are named from (a 250-character ``--out``
    is legal; its tagged sibling would not be)."""
    if len(name.encode("utf-8", "surrogateescape")) <= _MAX_STEM:
        return name
    digest = hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()[:12]
    short = name.encode("utf-8", "surrogateescape")[: _MAX_STEM - 13]
    return short.decode("utf-8", "ignore") + "~" + digest


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: Path) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


def _shown(exc: OSError, hidden: str | os.PathLike, shown: str | os.PathLike) -> OSError:
    """``exc`` naming ``shown`` where it named the hidden temporary ``hidden``."""
    if exc.filename is None or str(hidden) not in str(exc.filename):
        return exc
    return type(exc)(exc.errno, exc.strerror, str(exc.filename).replace(str(hidden), str(shown)))


def _write_target(path: str | os.PathLike, option: str | None = None) -> Path:
    """The regular file that writing ``path`` replaces: ``path`` itself or, for a symbolic
    link, its target. InputError for an empty name, a folder, a device, pipe or socket."""
    what = f"{option}: " if option else ""
    if not str(path).strip():
        raise InputError(f"{what}the file name is empty")
    try:
        mode = os.stat(path).st_mode  # follows links: /dev/stdout is a character device
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise InputError(f"{what}cannot use this file: {exc.strerror or exc}", path=path) from None
    if mode is not None and stat.S_ISDIR(mode):
        raise InputError(f"{what}this is a folder, not a file name", path=path)
    if mode is not None and not stat.S_ISREG(mode):
        raise InputError(
            f"{what}not a regular file (a device, pipe or socket): refusing to replace it; "
            "name a file",
            path=path,
        )
    return Path(os.path.realpath(path))


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """The one atomic write: yield a temporary file beside ``path``, renamed over it when
    the body succeeds (removed when it fails). ``mode`` is ``"w"`` (UTF-8 text) or
    ``"wb"``. A symbolic link is followed; a device, pipe or socket is refused
    (:func:`check_output_file`). Errors name ``path``, never the temporary file."""
    if mode not in ("w", "wb"):
        raise InputError(f"mode: 'w' or 'wb', not {mode!r}")
    target = _write_target(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    hidden = target.parent / f".{short_name(target.name)}."
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=hidden.name, suffix=".tmp")
    except OSError as exc:
        raise _shown(exc, hidden, path) from None
    try:
        # text: a file name that is not valid UTF-8 (surrogates) is written escaped
        text = {} if "b" in mode else {"encoding": "utf-8", "errors": "backslashreplace"}
        with os.fdopen(fd, mode, **text) as f:
            yield f
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise _shown(exc, tmp, path) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _is_stamped_output(path: str | os.PathLike) -> bool:
    named = current_output_file.get()
    return named is not None and os.path.realpath(path) == named


def _command_and_version() -> tuple[str, str]:
    return current_command.get(), __version__


def _stamp_text(text: str) -> str:
    command, version = _command_and_version()
    digest = _sha256(text.encode("utf-8"))
    return f"{_STAMP_LINE}{command} {version} sha256 {digest}\n{text}"


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_file`); the command's
    ``--out FILE`` (:data:`current_output_file`) gets its stamp line first."""
    stamped = _is_stamped_output(path)
    if stamped:
        text = _stamp_text(text)
    with atomic_file(path) as f:
        f.write(text)
    if stamped:
        results_written.set(str(path))


def json_number(x: Any) -> Any:
    """One number for JSON, the one NaN-to-null rule of every output file ("a number that
    does not exist is null"): ``None``, NaN and infinities -> ``None``; booleans and
    integers (numpy's too) stay what they are; other numbers -> a finite Python float."""
    if x is None:
        return None
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    value = float(x)
    return value if math.isfinite(value) else None


def strict_json(obj: Any) -> Any:
    """``obj`` made strict JSON: every number through :func:`json_number` (non-finite ones
    ``None``, numpy scalars Python ones), dict keys strings, tuples and arrays lists."""
    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | np.ndarray):
        return [strict_json(v) for v in obj]
    if isinstance(obj, bool | int | float | np.number | np.bool_):
        return json_number(obj)
    return obj


def _json_digest(obj: dict) -> str:
    return _sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """``atomic_write_text`` of ``json.dumps(obj, indent=2)``; NaN and inf become ``null``.
    The command's ``--out FILE`` (:data:`current_output_file`) gets an ``"isp_jax_output"``
    entry first (command, version, the hash of the rest)."""
    obj = strict_json(obj)
    if _is_stamped_output(path) and isinstance(obj, dict):
        command, version = _command_and_version()
        stamp = {"command": command, "version": version, "sha256": _json_digest(obj)}
        obj = {_STAMP_KEY: stamp} | obj
    text = json.dumps(obj, indent=2, allow_nan=False) + "\n"
    with atomic_file(path) as f:
        f.write(text)
    if _is_stamped_output(path):
        results_written.set(str(path))


def written_by_isp_jax(path: str | os.PathLike) -> bool:
    """``path`` is a single output file that isp-jax wrote and nobody changed since: its
    stamp (module docstring) holds the hash of the rest of the file."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return False
    if data.startswith(_STAMP_LINE.encode()):
        first, _, rest = data.partition(b"\n")
        words = first.decode("utf-8", "replace").split()
        return len(words) >= 2 and words[-2] == "sha256" and words[-1] == _sha256(rest)
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError):
        return False
    if not isinstance(obj, dict) or not isinstance(obj.get(_STAMP_KEY), dict):
        return False
    stamp = obj.pop(_STAMP_KEY)
    return stamp.get("sha256") == _json_digest(obj)


def sibling(out_dir: str | os.PathLike, kind: str) -> Path:
    """A fresh hidden sibling of ``out_dir``: ``.NAME.isp-jax-KIND-<pid>-<random>``."""
    out_dir = Path(out_dir)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    return out_dir.parent / f".{short_name(out_dir.name)}.isp-jax-{kind}-{tag}"


def _siblings(out_dir: Path, kind: str) -> list[tuple[Path, int]]:
    prefix = f".{short_name(out_dir.name)}.isp-jax-{kind}-"
    pattern = re.compile(rf"^{re.escape(prefix)}(\d+)-[0-9a-f]{{8}}$")
    try:  # names, not paths: the parent may be a large folder (/tmp)
        names = [n for n in os.listdir(out_dir.parent) if n.startswith(prefix)]
    except OSError:
        return []
    found = [(out_dir.parent / n, pattern.match(n)) for n in names]
    return sorted((p, int(m.group(1))) for p, m in found if m)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # our own leftovers are never in use by a running body
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _is_stage(path: Path) -> bool:
    """``path`` is a stage isp-jax made: its mark names it, or it holds a manifest (a run
    killed between writing the manifest and the swap)."""
    try:
        mark = (path / STAGE_MARK).read_bytes().strip()
    except OSError:
        mark = None
    return mark == os.fsencode(path.name) or read_manifest(path) is not None


def recover(out_dir: str | os.PathLike) -> None:
    """Clean up after a killed run into ``out_dir`` (see the module docstring); a folder
    of the user's named like a sibling is left alone."""
    out_dir = Path(out_dir)
    for path, pid in _siblings(out_dir, _NEW):
        if not _alive(pid) and _is_stage(path):
            shutil.rmtree(path, ignore_errors=True)
    for path, _ in _siblings(out_dir, _OLD):
        if read_manifest(path) is None:
            continue  # not a previous result: the user's
        if not out_dir.exists():
            os.rename(path, out_dir)  # the crash fell between the two renames: undo
        else:
            _discard(path)


def read_manifest(path: str | os.PathLike) -> dict | None:
    """The manifest of the result folder ``path``, or None when it has none or it is not
    a manifest (a JSON object with a ``command`` and ``version`` string and the ``files``
    list of the folder's files; ``sha256``, when there, an object of their hashes)."""
    try:
        obj = json.loads((Path(path) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(obj, dict):
        return None
    strings = all(isinstance(obj.get(k), str) and obj[k] for k in ("command", "version"))
    files = obj.get("files")
    listed = isinstance(files, list) and all(isinstance(f, str) and f for f in files)
    hashes = obj.get("sha256", {})
    hashed = isinstance(hashes, dict) and all(isinstance(h, str) for h in hashes.values())
    return obj if strings and listed and hashed else None


def _foreign_files(folder: Path, manifest: dict) -> list[str]:
    """What under ``folder`` isp-jax did not write, by its ``manifest``: files it does not
    list, listed files whose hash changed (edited since), links to folders, and folders
    holding none of the listed files (a user's empty folder). Sorted, relative names."""
    known = {*manifest["files"], MANIFEST}
    hashes = manifest.get("sha256", {})
    ours = {Path(f).parent.as_posix() for f in known} - {"."}
    ours = {str(Path(*Path(d).parts[: i + 1]).as_posix())
            for d in ours for i in range(len(Path(d).parts))}  # fmt: skip
    found = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        for name in files:
            name = (rel / name).as_posix()
            if name not in known:
                found.append(name)
            elif name in hashes and _file_sha256(folder / name) != hashes[name]:
                found.append(f"{name} (changed since isp-jax wrote it)")
        for d in dirs:
            name = (rel / d).as_posix()
            if (Path(root) / d).is_symlink() or name not in ours:
                found.append(name + "/")
    return sorted(found)


def is_result_dir(path: str | os.PathLike) -> bool:
    """``path`` is a folder written by isp_jax: it holds a valid manifest and only the
    files that the manifest lists."""
    manifest = read_manifest(path)
    return manifest is not None and not _foreign_files(Path(path), manifest)


def _probe_writable(folder: Path, what: str) -> None:
    """Create and remove a temporary folder in ``folder``: the only honest test (also as root)."""
    try:
        probe = tempfile.mkdtemp(dir=folder, prefix=".isp-jax-probe-")
    except OSError as exc:
        raise InputError(f"{what}: cannot write into {folder}: {exc.strerror or exc}") from None
    os.rmdir(probe)


def _existing_ancestor(path: Path) -> Path:
    for parent in path.absolute().parents:
        if parent.exists():
            return parent
    return Path("/")


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _refuse_inputs(target: Path, option: str, *, folder: bool, shown) -> None:
    """InputError when writing ``target`` would replace a file the command reads."""
    for name in current_inputs.get():
        if not name or not os.path.exists(name):
            continue
        source = Path(os.path.realpath(name))
        if (folder and _inside(source, target)) or source == target:
            held = "holds the command's input" if folder else "is the command's input"
            raise InputError(f"{option} {held} {name}: refusing to replace it", path=shown)


def _refuse_foreign_folder(out_dir: Path, option: str) -> None:
    if not any(out_dir.iterdir()):
        return
    manifest = read_manifest(out_dir)
    if manifest is None:
        why = "has an invalid" if (out_dir / MANIFEST).exists() else "has no"
        raise InputError(
            f"{option}: the folder is not empty and is not an isp-jax result ({why} {MANIFEST}); "
            "refusing to replace it: name a new or empty folder",
            path=out_dir,
        )
    foreign = _foreign_files(out_dir, manifest)
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise InputError(
            f"{option}: the folder holds files that isp-jax did not write ({foreign[0]}{more}); "
            "refusing to replace it: move them or name another folder",
            path=out_dir,
        )


def check_output_dir(out_dir: str | os.PathLike, *, option: str = "--out") -> Path:
    """Refuse, before any work, an ``out_dir`` that cannot be written or replaced.

    ``out_dir`` must be missing, an empty folder or a previous result (a valid
    :data:`MANIFEST` listing every file in it), not the empty name, the current folder
    or one above it, nor a folder holding one of :data:`current_inputs`; its parent (or
    the nearest existing ancestor, when folders are to be made) must be writable. A
    symbolic link is followed. Leftovers of a killed run are cleaned first
    (:func:`recover`). Returns the folder to write (the link's target for a link).
    """
    if not str(out_dir).strip():
        raise InputError(f"{option}: the folder name is empty")
    given = Path(out_dir)
    out_dir = Path(os.path.realpath(given))
    if _inside(Path(os.path.realpath(Path.cwd())), out_dir):
        raise InputError(
            f"{option}: this is the current folder or a folder above it; refusing to replace "
            "it: name a new folder",
            path=given,
        )
    _refuse_inputs(out_dir, option, folder=True, shown=given)
    if out_dir.parent.exists():
        recover(out_dir)
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError(f"{option} must be a folder; this is a file", path=given)
        _refuse_foreign_folder(out_dir, option)
    parent = out_dir.parent if out_dir.parent.exists() else _existing_ancestor(out_dir)
    if not parent.is_dir():
        raise InputError(f"{option}: {parent} is not a folder", path=given)
    _probe_writable(parent, option)
    return out_dir


def check_output_file(path: str | os.PathLike, *, option: str = "--out") -> Path:
    """Refuse, before any work, an output file that cannot be written or must not be replaced:
    the empty name, a folder, a device, pipe or socket, a file the command reads
    (:data:`current_inputs`), a place that cannot be written, and an existing file that
    isp-jax did not write or that was changed since (:func:`written_by_isp_jax`; an empty
    file holds nothing to lose). A symbolic link is followed. Returns the file to write."""
    target = _write_target(path, option)
    _refuse_inputs(target, option, folder=False, shown=path)
    if target.is_file() and target.stat().st_size and not written_by_isp_jax(target):
        raise InputError(
            f"{option}: the file exists and isp-jax did not write it (or it was changed "
            "since): refusing to replace it; remove it or name another file",
            path=path,
        )
    parent = target.parent if target.parent.exists() else _existing_ancestor(target)
    if not parent.is_dir():
        raise InputError(f"{option}: {parent} is not a folder", path=path)
    _probe_writable(parent, option)
    return target


def _manifest(stage: Path, command: str) -> dict:
    files = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())
    files = [f for f in files if f not in (MANIFEST, STAGE_MARK)]
    return {
        "command": command,
        "version": __version__,
        "files": files,
        "sha256": {f: _file_sha256(stage / f) for f in files},
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _discard(old: Path) -> Path | None:
    """Delete the previous result ``old`` file by file: the files its manifest lists (with
    their hashes, when it has them), then its folders once empty. Anything else (a file
    that appeared in it at the last moment) is kept: ``old`` is renamed to a visible
    ``NAME.isp-jax-kept-<time>`` beside it, which is returned (None when all is gone)."""
    manifest = read_manifest(old) or {"files": [], "sha256": {}}
    hashes = manifest.get("sha256", {})
    for name in [*manifest["files"], MANIFEST]:
        path = old / name
        if name in hashes and _file_sha256(path) != hashes[name]:
            continue
        with contextlib.suppress(OSError):
            if not path.is_symlink() and path.is_file():
                path.unlink()
    for root, _dirs, _files in sorted(os.walk(old), key=lambda w: -len(w[0])):
        with contextlib.suppress(OSError):
            os.rmdir(root)
    if not old.exists():
        return None
    name = old.name.split(".isp-jax-")[0].lstrip(".")
    kept = old.parent / f"{name}.isp-jax-kept-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}"
    os.rename(old, kept)
    return kept


def _swap(stage: Path, out_dir: Path, option: str = "--out") -> None:
    """``stage`` becomes ``out_dir``; the previous result is kept aside until then, and
    checked again: a file that appeared in it while the command ran stops the swap."""
    if not out_dir.exists():
        os.rename(stage, out_dir)  # a folder made meanwhile and not empty: ENOTEMPTY
        return
    old = sibling(out_dir, _OLD)
    os.rename(out_dir, old)
    foreign = _foreign_files(old, read_manifest(old)) if read_manifest(old) else None
    if foreign is None and any(old.iterdir()):
        foreign = sorted(p.name for p in old.iterdir())
    if foreign:
        os.rename(old, out_dir)
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise InputError(
            f"{option}: while the command ran, the folder came to hold files that isp-jax did "
            f"not write ({foreign[0]}{more}); nothing replaced, the new result discarded: move "
            "them or name another folder",
            path=out_dir,
        )
    os.rename(stage, out_dir)
    kept = _discard(old)
    if kept is not None:
        import warnings

        warnings.warn(f"files that appeared in the previous result at the last moment are "
                      f"kept in {kept}", stacklevel=3)  # fmt: skip


@contextlib.contextmanager
def staged_output_dir(out_dir: str | os.PathLike, *, command: str | None = None) -> Iterator[Path]:
    """Yield an empty staging folder; on success it replaces ``out_dir`` whole.

    See the module docstring: the folder is checked first
    (:func:`check_output_dir`), written as a hidden sibling (marked
    :data:`STAGE_MARK` while it is written), given its manifest (``command``
    defaults to :data:`current_command`) and swapped in by rename. On any exception
    the sibling is removed and ``out_dir`` is left as it was; an ``OSError`` names
    ``out_dir``, not the hidden sibling.
    """
    shown = out_dir
    out_dir = check_output_dir(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    stage = sibling(out_dir, _NEW)
    try:
        stage.mkdir()
        (stage / STAGE_MARK).write_bytes(os.fsencode(stage.name) + b"\n")
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise _shown(exc, stage, shown) from None
    try:
        yield stage
        (stage / STAGE_MARK).unlink()
        atomic_write_json(stage / MANIFEST, _manifest(stage, command or current_command.get()))
        os.chmod(stage, 0o755)
        _swap(stage, out_dir)
        results_written.set(str(shown))
    except OSError as exc:  # a full disk: name the result folder, not the hidden stage
        raise _shown(exc, stage, shown) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
