"""Measured grids, the public names in one place: the :class:`Grid` (:mod:`isp_jax.io.grid`),
its CSV format (:mod:`isp_jax.io.grid_csv`), the input formats and :func:`load_input`
(:mod:`isp_jax.io.formats`), and what is no file format: the paper's poses, grid specs
(``"AZ0:AZ1:STEP,EL0:EL1:STEP"``), the embedded examples, :func:`require_enough`.

The grid CSV format is described in :mod:`isp_jax.io.grid_csv`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from isp_jax._lazy import lazy_exports
from isp_jax.errors import InputError

if TYPE_CHECKING:
    from isp_jax.io.grid import Grid
    from isp_jax.models.setups import Setup

# name -> the io module that defines it, loaded on first use: a pointing run's fit asks this
# module for the examples' paths and never loads the grid machinery (#34)
_LAZY = {
    **dict.fromkeys(("Grid", "READOUT_COLUMNS", "SIGMA_COLUMNS", "Repeats", "average_repeats",
                     "directions_from_history"), "isp_jax.io.grid"),
    **dict.fromkeys(("MAX_READOUT_DEG", "ORDER_COLUMN", "format_grid", "write_grid"),
                    "isp_jax.io.grid_csv"),
    **dict.fromkeys(("INPUT_FORMATS", "load_input", "sniff_format"), "isp_jax.io.formats"),
}  # fmt: skip

__all__ = [
    "read_grid",
    "paper_poses",
    "parse_grid_spec",
    "grid_spec_axes",
    "example_grid_path",
    "example_truth_path",
    "example_run_path",
    "EXAMPLES",
    "require_enough",
    "MAX_SPEC_POSES",
    *_LAZY,
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)

#: the most poses parse_grid_spec builds (a sweep of a million poses is already large)
MAX_SPEC_POSES = 1_000_000


def read_grid(path: str | os.PathLike, setup: Setup | str = "paper") -> Grid:
    """Read and validate a measured grid of ``setup`` (the CSV format,
    :mod:`isp_jax.io.grid_csv`); a TPOINT run or an MMT log is refused, naming its format.

    ``setup`` is a built-in name, a setup TOML file or a :class:`Setup`; its joint
    commands are the command columns. InputError on any bad input.
    """
    from isp_jax.io.formats import load_input

    return load_input(path, "grid", setup)


# ---------------------------------------------------------------- poses


def paper_poses() -> tuple[np.ndarray, np.ndarray]:
    """The paper's 63 measurement poses ``(omega_rad, alpha_rad)`` (section "Experiment").

    Azimuth -20 to 20 deg step 5, elevation -20 to 10 deg step 5,
    elevation-major: for each elevation, all azimuths.
    """
    return parse_grid_spec("-20:20:5,-20:10:5")


def _parse_range(part: str, axis: str, limit: float, spec: str) -> np.ndarray:
    """``"A:B:STEP"`` (degrees, inclusive) -> the degrees of that range."""
    fields = part.split(":")
    if len(fields) != 3:
        raise InputError(f"grid spec {spec!r}: the {axis} range must be START:STOP:STEP")
    try:
        start, stop, step = (float(f) for f in fields)
    except ValueError:
        raise InputError(f"grid spec {spec!r}: {part!r} holds a non-number") from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise InputError(f"grid spec {spec!r}: {part!r} must be finite numbers")
    if step <= 0 or stop < start:
        raise InputError(f"grid spec {spec!r}: {axis} needs START <= STOP and STEP > 0")
    if max(abs(start), abs(stop)) > limit:
        raise InputError(f"grid spec {spec!r}: {axis} must lie within [-{limit:g}, {limit:g}] deg")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_SPEC_POSES:
        raise InputError(f"grid spec {spec!r}: {n} {axis} values is too many")
    return start + step * np.arange(n)


def grid_spec_axes(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """``"AZ0:AZ1:STEP,EL0:EL1:STEP"`` -> the two axes' values (degrees, inclusive)."""
    parts = spec.replace(" ", "").split(",")
    if len(parts) != 2:
        raise InputError(f"grid spec {spec!r} must be 'paper' or AZ0:AZ1:STEP,EL0:EL1:STEP")
    az_deg = _parse_range(parts[0], "azimuth", 360.0, spec)
    el_deg = _parse_range(parts[1], "elevation", 90.0, spec)
    if az_deg.size * el_deg.size > MAX_SPEC_POSES:
        raise InputError(f"grid spec {spec!r}: {az_deg.size * el_deg.size} poses is too many")
    return az_deg, el_deg


def parse_grid_spec(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """``"AZ0:AZ1:STEP,EL0:EL1:STEP"`` (degrees, inclusive) or ``"paper"`` -> poses, radians.

    Returns ``(omega_rad, alpha_rad)``, elevation-major (for each elevation,
    all azimuths), as :func:`paper_poses`.
    """
    if not isinstance(spec, str):
        raise InputError(f"spec must be a str, got {type(spec).__name__}")
    if spec.strip().lower() == "paper":
        return paper_poses()
    az_deg, el_deg = grid_spec_axes(spec)
    el_grid, az_grid = np.meshgrid(el_deg, az_deg, indexing="ij")
    return _deg_to_rad(az_grid.ravel()), _deg_to_rad(el_grid.ravel())


def _deg_to_rad(deg: np.ndarray) -> np.ndarray:
    """Degrees -> radians exactly as the CSV reader converts them (one rounding), so that a
    simulated grid writes 15, not 14.999999999999998 (``np.deg2rad`` rounds twice)."""
    from isp_jax.io.angle_text import to_radians

    return np.array([to_radians(repr(float(d)), "deg") for d in deg], dtype=np.float64)


#: the embedded SIMULATED examples (``experiments/make_example_grid.py``): name -> what it shows
EXAMPLES = {
    "paper_grid": "the paper's 63 poses with 2 arcsec of autocollimator noise (the default)",
    "paper_table2": "the paper's 63 poses with 720 arcsec of noise imitating Table 2",
}


#: the package's embedded examples (``isp_jax/examples/``)
_EXAMPLES_DIR = Path(__file__).parent / "examples"


def example_grid_path(name: str = "paper_grid") -> Path:
    """An embedded simulated example grid (the paper's 63 poses), ``NAME_simulated.csv``.

    ``"paper_grid"`` (default): realistic noise, a fit recovers its truth;
    ``"paper_table2"``: the imitation of the paper's Table 2 (0.2° of noise).
    Its truth is :func:`example_truth_path` ``(name)``.
    """
    if name not in EXAMPLES:
        raise InputError(f"example: expected one of {sorted(EXAMPLES)}, got {name!r}")
    return _EXAMPLES_DIR / f"{name}_simulated.csv"


def example_run_path() -> Path:
    """The real TPOINT run shipped with the package: the MMT's run of 2021-08-21
    (``mmt_k_and_e_20210821.dat``, from MMTObservatory/pytelpoint, BSD licence beside it),
    the one the pointing guide and tutorial fit; it is found wherever isp_jax is installed."""
    return _EXAMPLES_DIR / "mmt_k_and_e_20210821.dat"


def example_truth_path(grid_path: str | os.PathLike | None = None) -> Path:
    """The truth JSON beside an example grid: ``NAME_simulated.csv`` -> ``NAME_truth.json``."""
    path = Path(example_grid_path() if grid_path is None else grid_path)
    return path.with_name(path.stem.removesuffix("_simulated") + "_truth.json")


def require_enough(grid_or_n_used, n_free: int, path=None) -> None:
    """InputError unless there are at least as many usable readouts as free parameters.

    ``grid_or_n_used`` is a :class:`Grid`, anything with an ``n_used``
    attribute (a ``Problem``), or the count itself.
    """
    if hasattr(grid_or_n_used, "n_used"):
        n_used = int(grid_or_n_used.n_used)
        if path is None:
            path = getattr(grid_or_n_used, "source", None)
    else:
        n_used = int(grid_or_n_used)
    if n_used < n_free:
        raise InputError(
            f"{n_used} usable readouts for {n_free} free parameters: measure more poses"
            " or fix some terms (--free)",
            path=path,
        )
