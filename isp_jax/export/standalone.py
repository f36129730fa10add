"""Evaluate an isp-jax correction table without JAX: numpy and the standard library only
(``pip install numpy``: without it, importing this file says so in one line).

``isp-jax export`` copies this file into its folder as ``evaluate_correction.py``, next to
``correction_table.csv`` (the corrections on a regular grid of the nominal pose's two
envelope commands) and ``coefficients.json`` (the grid, the model's terms, the sign
convention). A controller loads the folder and interpolates bilinearly:

    from evaluate_correction import load
    table = load("export")
    corr = table.correction(first_deg, second_deg)   # solved command -> arcsec
    sent = table.corrected({"turntable_az": 10.0, "turntable_el": 5.0})  # degrees

Sign convention (also written in ``coefficients.json``): the command sent to each solved
joint is its nominal command plus the correction, ``sent = nominal + correction``.
Outside the table's grid every value is NaN: the table does not extrapolate.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

try:
    import numpy as np
except ImportError:  # the one dependency: say it, instead of a bare traceback
    raise ImportError(
        "evaluate_correction.py needs numpy (and nothing else): pip install numpy"
    ) from None

__all__ = ["CorrectionTable", "load", "COEFFICIENTS", "TABLE"]

COEFFICIENTS, TABLE = "coefficients.json", "correction_table.csv"


class CorrectionTable:
    """The exported table of one folder (module docstring)."""

    def __init__(self, folder):
        folder = Path(folder)
        self.meta = json.loads((folder / COEFFICIENTS).read_text(encoding="utf-8"))
        grid = self.meta["grid"]
        self.first, self.second = grid["first"]["command"], grid["second"]["command"]
        self.solved = tuple(self.meta["solved"])
        self.nominal = dict(self.meta["nominal"])
        self.axes = [np.asarray(grid[k]["values_deg"], float) for k in ("first", "second")]
        with open(folder / TABLE, encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
        shape = (self.axes[1].size, self.axes[0].size)
        self.values = {}
        for name in (*self.solved, *(f"{n}_sd" for n in self.solved)):
            column = f"{name.removesuffix('_sd')}_sd_arcsec" if name.endswith("_sd") else (
                f"correction_{name}_arcsec")  # fmt: skip
            cells = [float(r[column]) if r[column] else math.nan for r in rows]
            self.values[name] = np.asarray(cells, dtype=np.float64).reshape(shape)

    def _interpolate(self, what: str, first_deg, second_deg) -> np.ndarray:
        x, y = np.broadcast_arrays(np.asarray(first_deg, float), np.asarray(second_deg, float))
        out = []
        weights = []
        for value, axis in ((x, self.axes[0]), (y, self.axes[1])):
            step = axis[1] - axis[0]
            u = (value - axis[0]) / step
            inside = (u >= -1e-9) & (u <= axis.size - 1 + 1e-9)
            k = np.clip(np.floor(u), 0, axis.size - 2).astype(int)
            out.append((k, inside))
            weights.append(np.clip(u - k, 0.0, 1.0))
        (i, in_x), (j, in_y) = out
        t, s = weights
        v = self.values[what]
        result = ((1 - t) * (1 - s) * v[j, i] + t * (1 - s) * v[j, i + 1]
                  + (1 - t) * s * v[j + 1, i] + t * s * v[j + 1, i + 1])  # fmt: skip
        return np.where(in_x & in_y, result, np.nan)

    def correction(self, first_deg, second_deg) -> dict[str, np.ndarray]:
        """Solved command -> correction (arcsec) at the nominal pose ``(first, second)``
        (degrees of the two grid commands); NaN outside the grid."""
        return {n: self._interpolate(n, first_deg, second_deg) for n in self.solved}

    def sd(self, first_deg, second_deg) -> dict[str, np.ndarray]:
        """Solved command -> the correction's standard deviation (arcsec), interpolated."""
        return {n: self._interpolate(f"{n}_sd", first_deg, second_deg) for n in self.solved}

    def corrected(self, nominal_deg: dict) -> dict[str, np.ndarray]:
        """The commands to send (degrees): ``nominal_deg`` (every command of the pose; the
        solved ones may be left out when ``coefficients.json`` gives their nominal rule)
        with ``correction / 3600`` added to each solved command."""
        pose = {k: np.asarray(v, dtype=np.float64) for k, v in nominal_deg.items()}
        for name, rule in self.nominal.items():  # "0", "<command>" or "-<command>"
            if name not in pose:
                sign, source = (-1.0, rule[1:]) if rule.startswith("-") else (1.0, rule)
                pose[name] = 0.0 * pose[self.first] if rule == "0" else sign * pose[source]
        corr = self.correction(pose[self.first], pose[self.second])
        return pose | {n: pose[n] + corr[n] / 3600.0 for n in self.solved}


def load(folder) -> CorrectionTable:
    """The :class:`CorrectionTable` of an ``isp-jax export`` folder."""
    return CorrectionTable(folder)
