"""numpy with the position's functions evaluated once for many formulas (:class:`SharedTrig`).

The TPOINT terms are written one formula each (``models/tpoint/terms.py``): the eight
standard alt-az terms evaluate ten sines, cosines and tangents of the position, four of
them distinct. A model's corrections sum every term at the same position, at each step
of a readout's fixed point (``kinds/base.py``) and for each difference of an envelope's
sensitivity (``apply/prediction.py``), so sharing them is most of the arithmetic of a
pointing fit's envelope. Sharing returns the very array numpy would compute again: the
same values, bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SharedTrig"]


class SharedTrig:
    """numpy (any attribute), whose ``sin``, ``cos``, ``tan``, ``zeros_like`` and
    ``ones_like`` remember their result per argument object while the instance lives.

    Make one per evaluation at one position (its arguments are then the same objects);
    the results are read-only, as formulas written for ``jax.numpy`` never write into an
    array. An argument is held with its result, so its ``id`` is not reused meanwhile.
    """

    def __init__(self) -> None:
        self._seen: dict[tuple[str, int], tuple[object, np.ndarray]] = {}

    def __getattr__(self, name: str):
        return getattr(np, name)

    def _shared(self, name: str, x) -> np.ndarray:
        key = (name, id(x))
        hit = self._seen.get(key)
        if hit is not None and hit[0] is x:
            return hit[1]
        value = np.asarray(getattr(np, name)(x))
        value.flags.writeable = False
        self._seen[key] = (x, value)
        return value

    def sin(self, x) -> np.ndarray:
        return self._shared("sin", x)

    def cos(self, x) -> np.ndarray:
        return self._shared("cos", x)

    def tan(self, x) -> np.ndarray:
        return self._shared("tan", x)

    def zeros_like(self, x) -> np.ndarray:
        return self._shared("zeros_like", x)

    def ones_like(self, x) -> np.ndarray:
        return self._shared("ones_like", x)
