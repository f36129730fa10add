"""What every workflow returns: a frozen result that knows its JSON, writes its files only
through the report renderers, and says whether it is to be trusted.

A command's result is a frozen dataclass subclassing :class:`WorkflowResult`:

- ``to_json()``: the command's main JSON document (``fit.json``, ``design.json``, ...),
  complete whether or not anything is written;
- ``write(out)``: the files of the command at ``out``; a folder is staged and replaced whole
  (:func:`isp_jax.outputs.staged_output_dir`), a single file written atomically; what is
  written comes from ``render`` / ``render_file``, which call report renderers on the
  result's data and compute nothing;
- ``summary(out)``: the terminal summary (:mod:`isp_jax.report.summary`) the CLI prints;
- ``failure(out)``: the exception the CLI raises after writing (``NotConvergedError``,
  ``NotTrustedError``: exit 3), or None when the result is fine;
- ``remarks(out)`` and ``warnings(out)``: lines the CLI says after the summary (on stdout,
  as the summary) and warns on stderr; none by default.

The CLI's part is then the same for every command (:func:`isp_jax.cli.options.finish`).
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

from isp_jax.outputs import (
    atomic_write_json,
    check_output_dir,
    check_output_file,
    current_command,
    current_output_file,
    staged_output_dir,
)

__all__ = ["WorkflowResult"]


class WorkflowResult(ABC):
    """Base of the workflows' frozen results (see the module docstring)."""

    #: the command's name (``"design"``): the manifest's ``command`` and the summary's
    command: ClassVar[str] = ""
    #: what ``write`` makes at ``out``: ``"folder"`` (a result folder) or ``"file"``
    output: ClassVar[str] = "folder"

    @abstractmethod
    def to_json(self) -> dict:
        """The command's main JSON document, complete (nothing needs to be written)."""

    def render(self, folder: Path) -> None:
        """Write the result folder's files into the (staged, empty) ``folder`` (a result whose
        ``output`` is ``"folder"`` defines it; one of a single file is never asked)."""
        raise TypeError(f"{type(self).__name__} writes one file (output = {self.output!r})")

    def render_file(self, path: Path) -> None:
        """Write the one output file at ``path`` (default: ``to_json()`` as JSON)."""
        atomic_write_json(path, self.to_json())

    def write(self, out: str | os.PathLike) -> Path:
        """Write the result at ``out`` (a folder replaced whole, or one file) and return it.

        Raises:
            InputError: ``out`` cannot be written or must not be replaced (nothing written).
        """
        if self.output == "folder":
            target = check_output_dir(out)
            with staged_output_dir(out, command=self.command or None) as stage:
                self.render(stage)
            return target
        target = check_output_file(out)
        # the one output file is stamped as the CLI stamps its --out FILE, so that a later
        # write (from Python or the CLI) may replace it
        named = current_output_file.set(str(target))
        command = current_command.set(self.command or current_command.get())
        try:
            self.render_file(target)
        finally:
            current_command.reset(command)
            current_output_file.reset(named)
        return target

    @abstractmethod
    def summary(self, out: Path | None = None) -> dict:
        """The terminal summary of the command (:func:`isp_jax.report.summary.render_summary`)."""

    def failure(self, out: Path | None = None) -> Exception | None:
        """The error to raise once written (exit 3), or None when the result is fine."""
        return None

    def remarks(self, out: Path | None = None) -> list[str]:
        """Lines said after the summary (the verdict's reason, a note); none by default."""
        return []

    def warnings(self, out: Path | None = None) -> list[str]:
        """Warnings for stderr (whatever the summary's form); none by default."""
        return []
