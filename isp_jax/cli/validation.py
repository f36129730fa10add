"""Every command-line value checked at the edge, before any work.

:func:`check_arguments` runs in :func:`isp_jax.cli.main` after parsing and before the
subcommand: a blank value (``--terms ""``), a number outside the library's one table
:data:`isp_jax._arguments.BOUNDS`
(``--latitude-deg nan``, ``--harmonic-order 100000``, ``--seed=-1``) or an ``--out``
that cannot be written without destroying something
(:func:`isp_jax.outputs.check_output_file`, :func:`isp_jax.outputs.check_output_dir`)
is an :class:`~isp_jax.errors.InputError` (exit 2, one line), with nothing read,
computed or written. :func:`input_paths` names the files a command reads, so that no
``--out`` replaces them (:data:`isp_jax.outputs.current_inputs`).
"""

from __future__ import annotations

import argparse
import os
import re
import stat

from isp_jax._arguments import BOUNDS, MAX_DRAWS, Bound, bound_of
from isp_jax.errors import InputError
from isp_jax.outputs import check_output_dir, check_output_file, current_output_file

__all__ = [
    "Bound",
    "BOUNDS",
    "FILE_OUTPUTS",
    "MAX_DRAWS",
    "OneLineParser",
    "check_arguments",
    "input_paths",
]


#: the subcommands whose ``--out`` is one file (written stamped, replaced only when
#: isp-jax wrote it: :func:`isp_jax.outputs.check_output_file`); the others write a folder
FILE_OUTPUTS = ("simulate", "predict", "correct", "validate", "compare")


_NEGATIVE_VALUE = re.compile(r"^-\.?\d")


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors (an unknown option, ``--seed inf``) are one line
    on stderr and exit 2, as every other bad input (the usage is in ``--help``)."""

    def _parse_optional(self, arg_string: str):
        # A value that starts with a minus and a digit (``-40:40:20,-20:10:15``, ``-5``) is
        # a value, never an option: no option of isp-jax is spelled that way.
        if _NEGATIVE_VALUE.match(arg_string):
            return None
        return super()._parse_optional(arg_string)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser | None:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices.get(command)
    return None


def _flags(parser: argparse.ArgumentParser | None) -> dict[str, str]:
    """``dest`` -> how the user wrote it (``--latitude-deg``; a positional's metavar)."""
    if parser is None:
        return {}
    return {
        a.dest: (a.option_strings[-1] if a.option_strings else (a.metavar or a.dest))
        for a in parser._actions
    }


def input_paths(args: argparse.Namespace) -> tuple[str, ...]:
    """The values of ``args`` (other than ``--out``) that name an existing file or folder:
    what the command may read, and what no output may replace."""
    values = [v for k, v in vars(args).items() if k not in ("out", "command", "func")]
    values = [w for v in values for w in (v if isinstance(v, list | tuple) else [v])]
    return tuple(v for v in values if isinstance(v, str) and v.strip() and os.path.exists(v))


def _check_value(command: str, dest: str, value, flag: str) -> None:
    if isinstance(value, str) and not value.strip():
        raise InputError(f"{flag}: the value is empty")
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:  # a file name of bytes that are not UTF-8 (surrogates)
            shown = value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
            raise InputError(f"{flag}: '{shown}' is not valid UTF-8 text (a file name in "
                             "another encoding?): rename the file") from None  # fmt: skip
    if isinstance(value, str) and dest not in ("out", "command") and os.path.exists(value):
        mode = os.stat(value).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):  # reading a pipe waits forever
            raise InputError(f"{flag}: not a regular file (a pipe, device or socket): give a "
                             "file", path=value)  # fmt: skip
    bound = bound_of(dest, command)
    if bound is None or value is None:
        return
    if not bound.admits(value):
        raise InputError(f"{flag} must be {bound.text()}, got {value!r}")


def check_arguments(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """InputError for the first value of ``args`` (of the subcommand ``args.command``)
    that is blank or out of :data:`BOUNDS`, or for an unusable ``--out``."""
    flags = _flags(_subparser(parser, args.command))
    for dest, value in vars(args).items():
        if dest in ("command", "func"):
            continue
        flag = flags.get(dest, "--" + dest.replace("_", "-"))
        bounded = (args.command, dest) in BOUNDS or dest in BOUNDS
        for item in value if isinstance(value, list) and not bounded else [value]:
            _check_value(args.command, dest, item, flag)  # argparse reads "--steps=--" as []
    steps, walkers = getattr(args, "steps", None), getattr(args, "walkers", None)
    if steps is not None and steps * (walkers or 32) > MAX_DRAWS:
        raise InputError(
            f"--steps {steps} x --walkers {walkers or 32} is more than {MAX_DRAWS:,} draws: "
            "use fewer steps or walkers"
        )
    out = getattr(args, "out", None)
    if out is not None and args.command in FILE_OUTPUTS:
        current_output_file.set(str(check_output_file(out)))  # written stamped
    elif out is not None:
        check_output_dir(out)
