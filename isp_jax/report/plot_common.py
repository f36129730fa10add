"""What every matplotlib figure of the reports shares: Agg, a figure, a PNG, axis labels.

- :func:`new_figure`: a figure of a given size in inches, laid out by matplotlib's
  constrained layout (titles, labels and colour bars get the room they need);
- :func:`save_png`: draw it into an opaque PNG at the reports' resolution, with optional
  text metadata (what the figure was drawn from), and close it;
- :func:`command_label`: the axis label of a setup's command, by the setup's own names.

matplotlib is imported by :func:`pyplot`, when a figure is drawn, not by this module's
import. The fit's SVG figures (:mod:`isp_jax.report.svg`) need none of this; they share
:func:`command_label`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["DPI", "pyplot", "new_figure", "save_png", "command_label"]

#: the resolution of every PNG of the reports, dots per inch
DPI = 130

#: blank border of every figure, inches (constrained layout's padding)
_PAD_IN = 6.0 / 72

#: the paper's names of its turntable commands (the ``paper`` and ``elevation_outer`` setups)
_PAPER_COMMANDS = {"turntable_az": "turntable azimuth Ω", "turntable_el": "turntable elevation α"}
_PAPER_SETUPS = ("paper", "elevation_outer")


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (files only, no screen)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def new_figure(width_in: float, height_in: float):
    """A figure ``width_in`` x ``height_in`` inches at :data:`DPI`, with constrained layout."""
    fig = pyplot().figure(figsize=(width_in, height_in), dpi=DPI)
    _constrained(fig)
    return fig


def _constrained(fig) -> None:
    fig.set_layout_engine("constrained")
    fig.get_layout_engine().set(w_pad=_PAD_IN, h_pad=_PAD_IN)


def save_png(fig, path, metadata: dict[str, str] | None = None) -> Path:
    """Draw ``fig`` into the opaque (RGB) PNG ``path``, with ``metadata`` as its text chunks.

    The figure is closed afterwards, so long runs do not accumulate memory.
    """
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    path = Path(path)
    info = PngInfo()
    for key, value in (metadata or {}).items():
        info.add_itxt(key, str(value))
    try:
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        Image.fromarray(rgb).save(path, format="png", dpi=(DPI, DPI), pnginfo=info)
    finally:
        pyplot().close(fig)
    return path


def command_label(command: str, setup: str | None = None, unit: str = "°") -> str:
    """The axis label of the setup's command ``command``: its own name and its unit.

    The paper's setups add the paper's words and symbols (``turntable azimuth Ω (°)``);
    any other setup is labelled by its command names only (``yaw command (°)``).
    """
    if setup in _PAPER_SETUPS and command in _PAPER_COMMANDS:
        return f"{_PAPER_COMMANDS[command]} ({unit})"
    return f"{command} command ({unit})"
