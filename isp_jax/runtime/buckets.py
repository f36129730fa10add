"""Batch sizes rounded up to a bucket, so that calls of other sizes reuse one program.

A vmapped program is compiled once per batch size. Where each member's result is its own
(nothing is summed across the batch), padding the batch to :func:`bucket` members by
repeating its last one, and dropping the padding from the outputs, gives the same numbers
from one compiled program per bucket.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bucket", "pad_rows"]


def bucket(n: int, minimum: int = 16) -> int:
    """``n`` rounded up to a power of two, at least ``minimum``."""
    return max(int(minimum), 1 << (int(n) - 1).bit_length())


def pad_rows(x, size: int) -> np.ndarray:
    """``x`` padded along its first axis to ``size`` rows by repeating its last row."""
    x = np.asarray(x)
    if x.shape[0] in (0, size):  # (no rows: nothing to repeat)
        return x
    return np.pad(x, [(0, size - x.shape[0])] + [(0, 0)] * (x.ndim - 1), mode="edge")
