"""The ``isp-jax simulate`` workflow: a simulated grid from the exact forward model.

:func:`run` reads the poses (a grid spec, ``paper``, or a CSV of poses such as a
``design.csv``) and the truth (a JSON file or a mapping of term name to arcsec) and
simulates the grid (:func:`isp_jax.simulate.simulate_grid`). The :class:`SimulateResult`
writes it as a grid CSV (:func:`isp_jax.data.write_grid`) whose ``#`` comments say it is
simulated, with the setup, truth, noise and seed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.apply.tables import read_angle_table
from isp_jax.data import Grid, parse_grid_spec, write_grid
from isp_jax.errors import InputError
from isp_jax.models.setups import load_setup
from isp_jax.report.summary import simulate_summary
from isp_jax.simulate import simulate_grid
from isp_jax.workflows.result import WorkflowResult
from isp_jax.workflows.truth import read_truth

__all__ = ["SimulateResult", "run"]

#: the columns of a design.csv (or a measured grid) that are not poses
_NOT_POSES = ("order", "readout_az_arcsec", "readout_el_arcsec", "readout_az_deg",
              "readout_el_deg", "readout_az_rad", "readout_el_rad")  # fmt: skip


@dataclass(frozen=True)
class SimulateResult(WorkflowResult):
    """A simulated grid and what it was simulated with."""

    command: ClassVar[str] = "simulate"
    output: ClassVar[str] = "file"
    grid: Grid
    setup: object
    spec: str
    noise_arcsec: float
    seed: int
    truth_arcsec: dict | None

    def info(self) -> dict:
        """What the summary tells: the poses, setup, grid, noise, seed and truth."""
        return {"n_poses": self.grid.n_poses, "setup": getattr(self.setup, "name", self.setup),
                "grid": self.spec, "noise_arcsec": self.noise_arcsec, "seed": self.seed,
                "truth_arcsec": self.truth_arcsec}  # fmt: skip

    def to_json(self) -> dict:
        """:meth:`info` with the poses' commands and readouts (degrees)."""
        grid = self.grid
        poses = {f"{c}_deg": np.degrees(v).tolist() for c, v in grid.commands.items()}
        poses |= {"readout_az_deg": np.degrees(grid.readout_az).tolist(),
                  "readout_el_deg": np.degrees(grid.readout_el).tolist()}  # fmt: skip
        return self.info() | {"poses": poses}

    def render_file(self, path: Path) -> None:
        write_grid(path, self.grid, comments=(f"simulated: grid={self.spec}",), setup=self.setup)

    def summary(self, out: Path | None = None) -> dict:
        return simulate_summary(self.info(), out)


def _table_poses(path, setup):
    """The envelope commands of a CSV of poses (a design.csv), radians, rows in order."""
    setup = load_setup(setup)
    table = read_angle_table(path, ignore=_NOT_POSES)
    missing = [c for c in setup.envelope if c not in table]
    if missing:
        raise InputError(f"no column {', '.join(f'{c}_deg' for c in missing)}: a table of "
                         f"poses gives {' and '.join(setup.envelope)}", path=path)  # fmt: skip
    first, second = (table[c] for c in setup.envelope)
    if not (np.all(np.isfinite(first)) and np.all(np.isfinite(second))):
        raise InputError("an empty or non-finite angle: every pose needs both commands",
                         path=path)  # fmt: skip
    return first, second


def run(*, truth=None, noise_arcsec: float = 0.0, seed: int = 0, grid: str = "paper",
        setup="paper") -> SimulateResult:  # fmt: skip
    """Simulate a grid of ``setup`` at the poses of ``grid`` (``paper``, a grid spec
    ``AZ0:AZ1:STEP,EL0:EL1:STEP`` or a CSV of poses) with the error terms of ``truth`` (a
    JSON file or a mapping name -> arcsec; None: all zero), noise and seed.

    Raises:
        InputError: a bad truth, grid or option (nothing computed).
    """
    check_option("noise_arcsec", noise_arcsec, command="simulate", name="--noise-arcsec")
    check_option("seed", seed, command="simulate", name="--seed")
    if truth is not None and isinstance(truth, str | os.PathLike):
        truth = read_truth(truth)
    truth = dict(truth) if truth else None
    poses = _table_poses(grid, setup) if Path(grid).is_file() else parse_grid_spec(grid)
    simulated = simulate_grid(setup=setup, truth_arcsec=truth, noise_arcsec=noise_arcsec,
                              seed=seed, poses=poses)  # fmt: skip
    return SimulateResult(simulated, setup, str(grid), noise_arcsec, seed, truth)
