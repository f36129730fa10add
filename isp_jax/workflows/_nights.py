"""Several nights' inputs, read and checked once for every command that takes them
(``isp-jax fit A.dat B.dat ...``, ``sample A.dat B.dat ...``, ``validate``)."""

from __future__ import annotations

import os

import numpy as np

from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.kinds import get_kind
from isp_jax.selection.auto import method_word

__all__ = ["check_nights_model", "read_nights"]


def check_nights_model(model: str | None, terms: str | None, verb: str) -> None:
    """Several nights are modelled with TPOINT's named terms (``verb``: "fitted",
    "sampled"): InputError for another ``model`` or for a method of ``terms`` (``auto``)."""
    if model is not None and not get_kind(model).tpoint_names:
        raise InputError(f"several nights are {verb} with TPOINT's terms (--model tpoint)")
    if method_word(terms) is not None:
        raise InputError(f"--terms {method_word(terms)} chooses the terms of one night;"
                         " name the terms")  # fmt: skip


def _same_night(a, b) -> bool:
    """Two runs hold the same observations (the same file, or a copy of it)."""
    keys = ("obs_az", "obs_el", "raw_az", "raw_el")
    arrays = [(np.asarray(getattr(a, k)), np.asarray(getattr(b, k))) for k in keys]
    return all(x.shape == y.shape and np.array_equal(x, y) for x, y in arrays)


def read_nights(paths, format: str | None = None) -> list:
    """The pointing runs ``paths`` (one night each; ``format`` or by content): InputError
    naming the file when one is a grid, or when a night is given twice (the same file, or
    the same observations): its stars would count twice, as independent, and a held-out
    night would be scored with its own copy."""
    paths = [os.fspath(p) for p in paths]
    runs = []
    for i, path in enumerate(paths):
        source = load_input(path, format, setup="altaz")
        if source.source_kind == "grid":
            raise InputError("several inputs are nights of pointing runs, not grids", path=path)
        for earlier, run in zip(paths[:i], runs, strict=True):
            same_file = os.path.realpath(earlier) == os.path.realpath(path)
            if same_file or _same_night(run, source):
                how = "the same file" if same_file else "the same observations"
                raise InputError(f"this night is given twice ({how} as {earlier}): each night "
                                 "counts once; give each night once", path=path)  # fmt: skip
        runs.append(source)
    return runs
