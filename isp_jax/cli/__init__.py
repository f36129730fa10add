"""The ``isp-jax`` command line: a thin shell over the library.

Each subcommand lives in its own module here and exposes
``add_parser(subparsers)`` (which sets ``func`` on its parser) and a
``run(args) -> int``. This module only dispatches and maps errors to exit codes:
0 success, 2 bad input (one readable line on stderr, no traceback; also an
output that cannot be written and a request too large for memory), 3 a fit or
chain that did not converge or a result that is not to be trusted (written,
with the reasons), 130 interrupted (Ctrl-C; nothing partial is left in ``--out``), 141
the reader of the output went away (``isp-jax fit | head -1``; silent, as Unix tools are).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from typing import NoReturn

from isp_jax._progress import ENABLED as PROGRESS
from isp_jax._version import __version__
from isp_jax.cli.options import add_summary_options
from isp_jax.cli.process import GC_THRESHOLDS, exit_promptly, start_command_process
from isp_jax.errors import InputError, NotConvergedError, NotTrustedError

__all__ = ["main", "run", "exit_promptly", "GC_THRESHOLDS", "SUBCOMMANDS"]

# name -> module under isp_jax.cli; each module owns its options.
SUBCOMMANDS = (
    "fit",
    "simulate",
    "sample",
    "sweep",
    "predict",
    "correct",
    "apply",
    "design",
    "validate",
    "export",
    "compare",
)

EXIT_OK, EXIT_INPUT, EXIT_NOT_CONVERGED, EXIT_INTERRUPTED = 0, 2, 3, 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool killed by it


def _wanted(argv: list[str] | None) -> tuple[str, ...]:
    """The subcommands whose parsers ``argv`` needs: the one it names, else all (for help).

    Building a subcommand's parser imports what its options are built from (registries,
    priors: emcee and scipy.stats for ``sample``), so ``isp-jax fit`` builds only its own.
    """
    args = sys.argv[1:] if argv is None else argv
    first = next((a for a in args if not a.startswith("-")), None)
    if first is None and "--version" in args:
        return ()  # the version needs no subcommand's parser
    return (first,) if first in SUBCOMMANDS else SUBCOMMANDS


def _build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    # lazy: they import numpy, which `--version` does not need (#34)
    from isp_jax.cli.validation import OneLineParser

    parser = OneLineParser(
        prog="isp-jax",
        description="Calibration and parameter identification of two-axis gimbals "
        "(turntable + autocollimator ISP grids, alt-az pointing runs).",
    )
    parser.add_argument("--version", action="version", version=f"isp-jax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in _wanted(argv):
        try:
            module = importlib.import_module(f"isp_jax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"isp_jax.cli.{name}":
                raise
            continue
        add_summary_options(module.add_parser(sub))  # --quiet, --json on every command
    return parser


def main(argv: list[str] | None = None) -> int:
    # lazy: they import numpy, which `--version` does not need (#34)
    from isp_jax.cli.validation import check_arguments, input_paths
    from isp_jax.outputs import (
        current_command,
        current_inputs,
        current_output_file,
        results_written,
    )

    parser = _build_parser(argv)
    args = parser.parse_args(argv)
    shown = PROGRESS[0]  # restored below: main() called in a process leaves it as it was
    PROGRESS[0] = not args.quiet  # bars on stderr, on a terminal only (isp_jax._progress)
    token = current_command.set(args.command)
    inputs = current_inputs.set(input_paths(args))
    output = current_output_file.set(None)  # check_arguments names the --out FILE
    written = results_written.set(None)
    try:
        check_arguments(args, parser)  # every value, and --out, before any work
        return int(args.func(args) or EXIT_OK)
    except InputError as exc:
        return _fail(args, "error", exc, EXIT_INPUT)
    except NotTrustedError as exc:
        return _fail(args, "not trusted", exc, EXIT_NOT_CONVERGED)
    except NotConvergedError as exc:
        return _fail(args, "not converged", exc, EXIT_NOT_CONVERGED)
    except BrokenPipeError:  # the reader went away (`| head`): nothing to say to anyone
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except MemoryError:
        message = "not enough memory for this request: use fewer poses or a coarser grid"
        return _fail(args, "error", message, EXIT_INPUT)
    except OSError as exc:  # a disk full or a folder that became unwritable mid-run
        where = f": {exc.filename}" if exc.filename else ""
        if results_written.get() is not None and exc.filename is None:  # `> /dev/full`
            message = (f"the results are written to {results_written.get()}, but the summary "
                       f"could not be printed: {exc.strerror or exc}")  # fmt: skip
            return _fail(args, "error", message, EXIT_INPUT)
        return _fail(args, "error", f"{exc.strerror or exc}{where}", EXIT_INPUT)
    except KeyboardInterrupt as exc:
        said = str(exc) or "no partial result written"
        return _fail(args, "interrupted", said, EXIT_INTERRUPTED)
    finally:
        PROGRESS[0] = shown
        results_written.reset(written)
        current_output_file.reset(output)
        current_inputs.reset(inputs)
        current_command.reset(token)


def run() -> NoReturn:
    """The ``isp-jax`` command (the console script and ``python -m isp_jax``): :func:`main`
    on ``sys.argv`` as a process of its own (:mod:`isp_jax.cli.process`: the collector's
    thresholds, the prompt exit) and its exit code."""
    start_command_process()
    exit_promptly(main())


def _silence_stdout() -> None:
    """Point standard output at the null device, so that flushing it at exit (the rest of
    the buffer, for a reader that is gone) raises nothing."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _fail(args, kind: str, message, code: int) -> int:
    """One line on stderr, no traceback; the exit code."""
    text = " ".join(str(message).split())
    print(f"isp-jax {args.command}: {kind}: {text}", file=sys.stderr)
    return code
