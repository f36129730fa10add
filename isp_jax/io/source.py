"""What fit, sample, design and the reports ask of measured data, whatever its format: the
:class:`Source` protocol of a grid of poses (:class:`~isp_jax.io.grid.Grid`) and of a
pointing run (:class:`~isp_jax.io.tpoint_file.PointingRun`).

Code above the io layer asks the source (``source.source_kind``, ``source.format``,
``source.used_readouts(...)``, ...) instead of testing its type; ``source_kind`` is the
word a model kind's ``sources`` name (:class:`isp_jax.kinds.base.ModelKind`).
``tests/test_kinds_registry.py`` fails on an ``isinstance`` test against ``Grid`` or
``PointingRun`` outside the io layer.
"""

from __future__ import annotations

from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

__all__ = ["Source", "SOURCE_KINDS", "is_source"]

#: the kinds of source: a grid of commanded poses, a pointing run of stars
SOURCE_KINDS = ("grid", "run")


@runtime_checkable
class Source(Protocol):
    """Measured data a problem is built from.

    Attributes:
        source_kind: ``"grid"`` (commanded poses, readouts) or ``"run"`` (stars on a mount).
        format: the name of the input format it was read in
            (:data:`isp_jax.io.formats.INPUT_FORMATS`).
        source: the file it was read from (or a description).
        comments: the file's comment lines.
        lines: the file line of each observation (1-based).
    """

    source_kind: ClassVar[str]
    format: str
    source: str
    comments: tuple[str, ...]
    lines: np.ndarray

    @property
    def n_obs(self) -> int:
        """The number of observations (a grid's poses, a run's stars), masked ones included."""
        ...

    @property
    def n_used(self) -> int:
        """The number of measured readouts a fit uses."""
        ...

    def used_readouts(self, channels) -> np.ndarray:
        """``(n_obs, len(channels))`` bool: where each observation's channel is fitted."""
        ...

    def describe(self) -> dict:
        """The JSON of the input (``fit.json``'s ``"input"``): format, counts, caption."""
        ...


def is_source(value) -> bool:
    """Whether ``value`` is measured data (a :class:`Source`), not a path."""
    return isinstance(value, Source) and getattr(value, "source_kind", None) in SOURCE_KINDS
