"""How the workflows name their keywords in errors: as the library and the command line
both spell them (``terms (--terms)``), so one message serves Python and the CLI."""

from __future__ import annotations

__all__ = ["arg"]

_FLAGS = {"from_model": "--from"}  # library arguments whose option is named otherwise


def arg(name: str) -> str:
    """An argument as the library and the command line both name it: ``terms (--terms)``
    (``from_model (--from)``: the option's own name, not one that does not exist)."""
    return f"{name} ({_FLAGS.get(name, '--' + name.replace('_', '-'))})"
