"""The input formats, one registry of reader objects, and the one entry :func:`load_input`.

``INPUT_FORMATS`` (name -> :class:`~isp_jax.io.format_base.InputFormat`) gives the
``--format`` choices and their help, :func:`sniff_format` detects a file's format by
asking each reader about its lines, and :func:`load_input` reads a path with the named or
detected reader. Adding a format is one reader class and one entry here (ARCHITECTURE.md,
"Adding an input format").
"""

from __future__ import annotations

import os
from pathlib import Path

from isp_jax._arguments import check_path
from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.io.format_base import LIKELY, SURE, InputFormat
from isp_jax.io.grid_format import GridCsv
from isp_jax.io.mmt_log import MmtLog
from isp_jax.io.tpoint_file import TpointRun

__all__ = ["INPUT_FORMATS", "FALLBACK", "get_format", "sniff_format", "load_input"]

#: the input formats :func:`load_input` reads, name -> reader (``--format``'s choices)
INPUT_FORMATS: dict[str, InputFormat] = {f.name: f for f in (GridCsv(), TpointRun(), MmtLog())}
#: what a file is when no line claims it for another format
FALLBACK = "grid"
#: the lines a format is detected from (a TPOINT run's first records, an MMT log's first block)
SNIFF_LINES = 200


def get_format(name: str) -> InputFormat:
    """The reader of ``name``; InputError listing the formats otherwise."""
    if name not in INPUT_FORMATS:
        raise InputError(f"format must be one of {', '.join(INPUT_FORMATS)}, got {name!r}")
    return INPUT_FORMATS[name]


def sniff_format(text: str) -> str:
    """The name of the format of ``text``: the first line a reader is sure of decides; else
    the first format a line was likely of; else :data:`FALLBACK` (a grid).

    The readers are asked in the registry's order, the fallback's last (a grid's header
    decides only when no other format claims the line: a ``!`` comment line before it is
    TPOINT's likely line, so a TPOINT run's comments are not taken for a grid).
    """
    readers = [f for n, f in INPUT_FORMATS.items() if n != FALLBACK] + [INPUT_FORMATS[FALLBACK]]
    likely = None
    for raw in text.splitlines()[:SNIFF_LINES]:
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        for reader in readers:
            claim = reader.sniff_line(line)
            if claim == SURE:
                return reader.name
            if claim == LIKELY:
                likely = likely or reader.name
                break
    return likely or FALLBACK


def load_input(path: str | os.PathLike, format: str | None = None, setup="paper"):
    """A measured grid (``Grid``) or a pointing run (``PointingRun``) from ``path``.

    ``format`` is a name of :data:`INPUT_FORMATS` (``"grid"``, ``"tpoint"``, ``"mmtlog"``)
    or ``None``: detected from the file (:func:`sniff_format`). A file detected as
    another format than the one named (other than the fallback, a grid) is refused with
    the format it looks like.
    """
    reader = None if format is None else get_format(format)
    path = Path(check_path("path", path))
    # Latin-1 is allowed while sniffing: a TPOINT run may be Latin-1, a grid is then
    # re-read strictly as UTF-8 by its reader.
    detected = sniff_format(read_user_text(path, "a grid or run", latin1_fallback=True))
    if reader is None:
        reader = INPUT_FORMATS[detected]
    elif detected not in (reader.name, FALLBACK):
        other = INPUT_FORMATS[detected]
        raise InputError(f"this looks like format {detected!r} ({other.help}), not "
                         f"{reader.name!r}; read it with load_input(path, format={detected!r}) "
                         f"(the command line's --format {detected})", path=path)  # fmt: skip
    return reader.read(path, setup)
