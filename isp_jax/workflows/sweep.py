"""The ``isp-jax sweep`` workflow: a surface over the turntable pose (Ω, α).

:func:`run` lays out the poses (a grid spec with a step per axis, or ``DEG0:DEG1:N`` counts
per axis, the older spelling) and evaluates the quantity over them
(:func:`isp_jax.sweep.pose_surface`: vmapped, chunked, sharded over the local devices). The
:class:`SweepResult`'s folder is ``sweep.npz`` and ``sweep.png``
(:func:`isp_jax.report.sweep_report.write_sweep`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.data import MAX_SPEC_POSES, grid_spec_axes
from isp_jax.errors import InputError
from isp_jax.models.setups import load_setup
from isp_jax.report.summary import sweep_summary
from isp_jax.report.sweep_report import write_sweep
from isp_jax.sweep import QUANTITIES, Quantity, pose_surface
from isp_jax.workflows.result import WorkflowResult

__all__ = ["SweepResult", "run", "parse_range", "DEFAULT_OMEGA", "DEFAULT_ALPHA"]

#: the default axes (Figure 7's range), as ``DEG0:DEG1:N``
DEFAULT_OMEGA, DEFAULT_ALPHA = "-40:40:161", "-20:20:81"


@dataclass(frozen=True)
class SweepResult(WorkflowResult):
    """A quantity over the poses: ``surface`` ``[rows α, columns Ω]`` in the quantity's unit."""

    command: ClassVar[str] = "sweep"
    quantity: Quantity
    setup: object
    omega_deg: np.ndarray
    alpha_deg: np.ndarray
    surface: np.ndarray

    def info(self) -> dict:
        """What the summary tells: the quantity, unit, setup, poses and the range."""
        return {"quantity": self.quantity.name, "unit": self.quantity.unit,
                "setup": self.setup.name, "n_poses": self.surface.size,
                "min": float(np.min(self.surface)),
                "max": float(np.max(self.surface))}  # fmt: skip

    def to_json(self) -> dict:
        """:meth:`info` with the description, the axes and the surface (rows α)."""
        return self.info() | {"description": self.quantity.description,
                              "omega_deg": self.omega_deg.tolist(),
                              "alpha_deg": self.alpha_deg.tolist(),
                              "surface": self.surface.tolist()}  # fmt: skip

    def render(self, folder: Path) -> None:
        write_sweep(folder, self.quantity, self.setup, self.omega_deg, self.alpha_deg,
                    self.surface)  # fmt: skip

    def summary(self, out: Path | None = None) -> dict:
        return sweep_summary(self.info(), out)


def parse_range(text: str, option: str) -> np.ndarray:
    """``"DEG0:DEG1:N"`` -> ``N`` points from DEG0 to DEG1 inclusive (degrees)."""
    parts = str(text).split(":")
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except (IndexError, ValueError):
        raise InputError(
            f"{option}: expected DEG0:DEG1:N (e.g. -40:40:161), got {text!r}"
        ) from None
    if len(parts) != 3 or n < 1 or not np.isfinite([start, stop]).all():
        raise InputError(
            f"{option}: expected DEG0:DEG1:N with finite ends and N >= 1, got {text!r}"
        )
    if max(abs(start), abs(stop)) > 360.0:
        raise InputError(f"{option}: angles are degrees within [-360, 360], got {text!r}")
    if n > MAX_SPEC_POSES:
        raise InputError(f"{option}: {n} points is more than {MAX_SPEC_POSES}, got {text!r}")
    return np.linspace(start, stop, n)


def _axes(grid, omega, alpha) -> tuple[np.ndarray, np.ndarray]:
    """Ω and α (degrees) from ``grid`` (steps) or ``omega``/``alpha`` (counts)."""
    if grid is not None:
        if omega is not None or alpha is not None:
            raise InputError("--grid gives both axes: leave out --omega and --alpha")
        return grid_spec_axes(grid)
    return (parse_range(omega or DEFAULT_OMEGA, "--omega"),
            parse_range(alpha or DEFAULT_ALPHA, "--alpha"))  # fmt: skip


def run(
    *,
    quantity: str = "eta",
    grid: str | None = None,
    omega: str | None = None,
    alpha: str | None = None,
    setup="paper",
    chunk: int | None = None,
) -> SweepResult:
    """``quantity`` (:data:`isp_jax.sweep.QUANTITIES`) over the poses of ``grid``
    (``OMEGA0:OMEGA1:STEP,ALPHA0:ALPHA1:STEP``) or of ``omega`` and ``alpha``
    (``DEG0:DEG1:N`` each; default Figure 7's range), for ``setup``; ``chunk`` points per
    compiled chunk (default the quantity's).

    Raises:
        InputError: an unknown quantity, bad axes, too many poses, an option out of bounds.
    """
    check_option("chunk", chunk, command="sweep", name="--chunk")
    if quantity not in QUANTITIES:
        raise InputError(f"--quantity must be one of {', '.join(sorted(QUANTITIES))}, got "
                         f"{quantity!r}")  # fmt: skip
    omega_deg, alpha_deg = _axes(grid, omega, alpha)
    if omega_deg.size * alpha_deg.size > MAX_SPEC_POSES:
        raise InputError(
            f"--omega x --alpha: {omega_deg.size} x {alpha_deg.size} = "
            f"{omega_deg.size * alpha_deg.size} poses is more than {MAX_SPEC_POSES}; use "
            "fewer points"
        )
    setup = load_setup(setup)
    q = QUANTITIES[quantity]
    surface = pose_surface(q.name, omega_deg, alpha_deg, setup=setup, chunk_size=chunk)
    return SweepResult(q, setup, omega_deg, alpha_deg, surface)
