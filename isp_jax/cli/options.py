"""Options shared by several subcommands, with choices and help built from the registries.

Each registry lives once in the library (setups: :data:`isp_jax.models.setups.SETUPS`;
models: :data:`isp_jax.kinds.catalog.MODELS`); the command line only reads them.
"""

from __future__ import annotations

import json
import sys

from isp_jax.errors import InputError

__all__ = [
    "add_setup_option",
    "add_model_option",
    "add_format_option",
    "add_summary_options",
    "registry_option",
    "setup_help",
    "parse_names",
    "parse_fixed",
    "say",
    "print_summary",
    "finish",
    "options_of",
]


def setup_help(default: str = "paper") -> str:
    """One help line per built-in setup, then how to give a file."""
    # lazy: the registries import JAX, which a linear fit never imports (#34)
    from isp_jax.models.setups import SETUPS

    names = "; ".join(f"{name}: {s.description}" for name, s in SETUPS.items())
    return (
        f"the gimbal: a built-in setup name ({names}) or a setup TOML file describing your "
        f"own gimbal's joints (see the README; default {default})"
    )


def add_setup_option(parser, *, default: str | None = "paper", extra: str = "") -> None:
    """``--setup NAME|FILE.toml``."""
    parser.add_argument(
        "--setup",
        default=default,
        metavar="NAME|FILE.toml",
        help=setup_help(default or "paper") + extra,
    )


def registry_option(parser, flag: str, registry, *, default, what: str, type=None) -> None:
    """An option whose choices and help are the entries of ``registry`` (name -> help text,
    or objects with a ``help`` attribute: the criteria, samplers and moves); ``type``
    converts the value before it is checked (``str.upper``: ``--criterion a``)."""
    entries = "; ".join(f"{k}: {getattr(v, 'help', v)}" for k, v in registry.items())
    shown = "none" if default is None else default
    parser.add_argument(flag, type=type, choices=tuple(registry), default=default,
                        help=f"{what} ({entries}; default {shown})")  # fmt: skip


def add_format_option(parser) -> None:
    """``--format`` with the choices of :data:`isp_jax.data.INPUT_FORMATS`."""
    # lazy: the registries import JAX, which a linear fit never imports (#34)
    from isp_jax.data import INPUT_FORMATS

    registry_option(
        parser, "--format", INPUT_FORMATS, default=None, what="input format, detected if not given"
    )


def add_model_option(parser, *, help_text: str) -> None:
    """``--model`` with the choices of :data:`isp_jax.kinds.catalog.MODELS`."""
    # lazy: the registries import JAX, which a linear fit never imports (#34)
    from isp_jax.kinds.catalog import MODELS

    parser.add_argument("--model", choices=MODELS, default=None, help=help_text)


def parse_names(text: str | None, option: str) -> list[str] | None:
    """``"a,b"`` -> ``["a", "b"]`` (None stays None); InputError on empty names."""
    if text is None:
        return None
    names = [w.strip() for w in text.split(",")]
    if not names or any(not n for n in names):
        raise InputError(f"{option}: expected comma-separated names, got {text!r}")
    return names


def parse_fixed(text: str | None) -> dict[str, float] | None:
    """``"a=1.5,b=-3"`` -> ``{"a": 1.5, "b": -3.0}`` (arcsec); InputError when malformed."""
    if text is None:
        return None
    fixed = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = float("nan")
        if not sep or not name.strip() or number != number or abs(number) == float("inf"):
            raise InputError(f"--fix: expected name=arcsec (a finite number), got {item!r}")
        if name.strip() in fixed:  # which value would win is a guess: refuse it
            first = fixed[name.strip()]
            raise InputError(f"--fix: {name.strip()} is given twice ({first:g} and "
                             f"{number:g}); give each term once")  # fmt: skip
        fixed[name.strip()] = number
    return fixed


def add_summary_options(parser) -> None:
    """``--quiet`` and ``--json``: what the command prints on stdout when it is done."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--quiet", action="store_true",
        help="print no summary (errors still go to stderr; the exit code tells the verdict)",
    )  # fmt: skip
    group.add_argument(
        "--json", action="store_true",
        help="print the summary as one JSON object on stdout (and nothing else there)",
    )  # fmt: skip


def say(args, text: str) -> None:
    """A line for the user: on stdout, on stderr with ``--json`` (stdout is the JSON), not
    at all with ``--quiet``."""
    if getattr(args, "quiet", False):
        return
    print(text, file=sys.stderr if getattr(args, "json", False) else sys.stdout)


def print_summary(args, summary: dict) -> None:
    """The terminal summary of a command (:mod:`isp_jax.report.summary`): the text, the
    JSON object with ``--json``, nothing with ``--quiet``."""
    if getattr(args, "quiet", False):
        return
    # lazy: the report package (its figure stack, 35 modules) is not needed to build parsers
    from isp_jax.report.summary import render_summary, summary_json

    if getattr(args, "json", False):
        print(json.dumps(summary_json(summary), allow_nan=False))
        return
    print(render_summary(summary))


#: what the command line parses that is not a keyword of the command's workflow
_CLI_ONLY = ("command", "func", "out", "quiet", "json")


def options_of(args, *, leave_out=()) -> dict:
    """The parsed options of ``args`` as the keywords of the command's workflow ``run``
    (by their ``dest``), without the CLI's own (``--out``, ``--quiet``, ``--json``)."""
    return {k: v for k, v in vars(args).items() if k not in (*_CLI_ONLY, *leave_out)}


def finish(args, result) -> int:
    """The end of every command: the workflow's ``result`` written to ``--out`` (when the
    command has one and it is given), its summary printed, then its remarks (as ``say``)
    and warnings (stderr), its failure raised (exit 3)."""
    out = getattr(args, "out", None)
    written = result.write(out) if out is not None else None
    if not getattr(args, "quiet", False):  # --quiet: no summary built, as none is printed
        print_summary(args, result.summary(written))
    for line in result.remarks(written):
        say(args, line)
    for line in result.warnings(written):
        print(line, file=sys.stderr)
    failure = result.failure(written)
    if failure is not None:
        raise failure
    return 0
