"""Reading a user's input file as text, with one clear error for each way it can fail."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from isp_jax.errors import InputError

__all__ = ["read_user_text"]


def read_user_text(path: Path, kind: str, *, latin1_fallback: bool = False) -> str:
    """The text of ``path`` (UTF-8, BOM allowed); InputError for a missing, unreadable,
    binary or (unless ``latin1_fallback``) non-UTF-8 file. ``kind`` names what the file
    should be ("a CSV grid", "a TPOINT run") in the messages."""
    try:
        mode = os.stat(path).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):  # a pipe would wait forever
            raise InputError(f"not a regular file (a pipe, device or socket): {kind} is a "
                             "file", path=path)  # fmt: skip
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except IsADirectoryError:
        raise InputError(f"is a folder, not {kind}", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror}", path=path) from None
    if b"\x00" in raw[:65536]:
        raise InputError(f"this is a binary file, not {kind}", path=path)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if latin1_fallback:  # old TPOINT files are often Latin-1
            return raw.decode("latin-1")
        line, column = _line_and_column(raw, exc.start)
        raise InputError(
            f"not a UTF-8 text file: column {column} holds byte 0x{raw[exc.start]:02X} "
            f"(a Latin-1 or Windows file? save it as UTF-8); {kind} is UTF-8 text",
            path=path,
            line=line,
        ) from None


def _line_and_column(raw: bytes, offset: int) -> tuple[int, int]:
    """1-based line and column (in characters of the valid UTF-8 before it) of byte ``offset``."""
    start = raw.rfind(b"\n", 0, offset) + 1
    before = raw[start:offset].decode("utf-8", errors="replace")
    return raw.count(b"\n", 0, offset) + 1, len(before) + 1
