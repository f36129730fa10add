"""The ``isp-jax`` command line: a thin shell over the library.

Each subcommand lives in its own module here and exposes
``add_parser(subparsers)`` (which sets ``func`` on its parser) and a
``run(args) -> int``. This module only dispatches and maps errors to exit codes:
0 success, 2 bad input (one readable line on stderr, no traceback),
3 a fit or chain that did not converge.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from isp_jax._cache import enable_compilation_cache
from isp_jax.errors import InputError, NotConvergedError

__all__ = ["main", "SUBCOMMANDS"]

# name -> module under isp_jax.cli; each module owns its options.
SUBCOMMANDS = ("fit", "simulate", "sample", "sweep")

EXIT_OK, EXIT_INPUT, EXIT_NOT_CONVERGED = 0, 2, 3


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="isp-jax",
        description="Calibration and parameter identification of two-axis gimbals "
        "(turntable + autocollimator ISP grids, alt-az pointing runs).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(f"isp_jax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"isp_jax.cli.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    enable_compilation_cache()
    try:
        return int(args.func(args) or EXIT_OK)
    except InputError as exc:
        print(f"isp-jax {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except NotConvergedError as exc:
        print(f"isp-jax {args.command}: not converged: {exc}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    except KeyboardInterrupt:
        print(f"isp-jax {args.command}: interrupted; no partial result written", file=sys.stderr)
        return 130
