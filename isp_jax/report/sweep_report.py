"""The ``isp-jax sweep`` folder: the surface as ``sweep.npz`` and as a colour map.

:func:`write_sweep` writes into a (staged, empty) folder ``sweep.npz`` (arrays: surface
[rows α, columns Ω], omega_deg, alpha_deg; strings: quantity, unit, setup, description,
axes) and ``sweep.png`` (:func:`isp_jax.report.plot_grid.plot_surface`, axes named by the
setup's two envelope commands).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.plot_common import command_label
from isp_jax.report.plot_grid import plot_surface

__all__ = ["write_sweep"]


def write_sweep(folder, quantity, setup, omega_deg, alpha_deg, surface) -> None:
    """``sweep.npz`` and ``sweep.png`` of ``quantity`` (a :class:`isp_jax.sweep.Quantity`)
    over the poses of ``setup`` into ``folder``."""
    folder, q = Path(folder), quantity
    np.savez(
        folder / "sweep.npz", surface=surface, omega_deg=omega_deg, alpha_deg=alpha_deg,
        quantity=q.name, unit=q.unit, setup=setup.name, description=q.description,
        axes=np.array(["alpha_deg", "omega_deg"]),
    )  # fmt: skip
    first, second = setup.envelope
    labels = (command_label(first, setup.name), command_label(second, setup.name))
    plot_surface(folder / "sweep.png", omega_deg, alpha_deg, surface, label=f"{q.name} ({q.unit})",
                 title=f"{q.description} ({setup.name} setup)", labels=labels)  # fmt: skip
