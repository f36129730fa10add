"""What an input format is: a reader object of the registry
:data:`isp_jax.io.formats.INPUT_FORMATS` (name, help, a line test for detecting the
format, the reader).

A format is detected line by line (:func:`isp_jax.io.formats.sniff_format`): each
reader says of one line whether it is surely its own (:data:`SURE`, the file is that
format), likely its own (:data:`LIKELY`: taken if no line is sure) or tells nothing (0).
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from typing import ClassVar

__all__ = ["InputFormat", "SURE", "LIKELY"]

#: a line only this format writes: the file is of this format
SURE = 2
#: a line this format writes and a grid's header would not: this format unless a line is sure
LIKELY = 1


class InputFormat(ABC):
    """One input format: subclass, set ``name`` and ``help``, write ``sniff_line`` and ``read``.

    Attributes:
        name: the ``--format`` choice and ``load_input(format=...)`` (a contract).
        help: what the format is, one line (the CLI's help).
    """

    name: ClassVar[str]
    help: ClassVar[str]

    @abstractmethod
    def sniff_line(self, line: str) -> int:
        """:data:`SURE`, :data:`LIKELY` or 0 for one stripped, non-blank, non-``#`` line."""

    @abstractmethod
    def read(self, path: str | os.PathLike, setup="paper"):
        """The :class:`~isp_jax.io.source.Source` in ``path``; InputError naming the line when
        malformed. ``setup`` is the grid's setup (a pointing run is read through its mount)."""

    def __repr__(self) -> str:
        return f"<input format {self.name!r}: {self.help}>"
