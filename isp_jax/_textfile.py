"""Reading a user's input file as text, with one clear error for each way it can fail."""

from __future__ import annotations

from pathlib import Path

from isp_jax.errors import InputError

__all__ = ["read_user_text"]


def read_user_text(path: Path, kind: str, *, latin1_fallback: bool = False) -> str:
    """The text of ``path`` (UTF-8, BOM allowed); InputError for a missing, unreadable,
    binary or (unless ``latin1_fallback``) non-UTF-8 file. ``kind`` names what the file
    should be ("a CSV grid", "a TPOINT run") in the messages."""
    try:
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
        raise InputError(
            f"not a UTF-8 text file (byte {exc.start}); {kind} is text", path=path
        ) from None
