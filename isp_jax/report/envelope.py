"""The envelope figure: where the calibrated gimbal will still miss, with the 95 % band.

:func:`plot_envelope` draws, per channel, the half-width of the 95 % band of the
predicted error over the envelope (:func:`isp_jax.apply.envelope.envelope_map`), the
measured poses as dots and the largest value marked and written in the title.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from isp_jax.report.plot_common import command_label
from isp_jax.report.plot_model import plot_envelope_maps

__all__ = ["plot_envelope", "render_envelope", "envelope_section"]

_NAMES = {"az": "azimuth", "el": "elevation"}


def _plain(env) -> SimpleNamespace:
    """What the figure reads of an ``EnvelopeMap``, as plain arrays."""
    fields = ("names", "first_deg", "second_deg", "half_width95", "largest")
    return SimpleNamespace(**{f: getattr(env, f) for f in fields})


def plot_envelope(env, path, *, measured=None) -> Path:
    """The 95 % half-width maps of ``env`` (an ``EnvelopeMap``) into the SVG ``path``.

    ``measured``: ``(first_deg, second_deg)`` of the measured poses, drawn as dots.
    Drawn by :func:`isp_jax.report.plot_model.plot_envelope_maps`.
    """
    return plot_envelope_maps(_plain(env), path, measured=measured)


def render_envelope(env, path, *, measured=None, setup: str | None = None) -> Path:
    """:func:`plot_envelope` with the axes labelled by the setup's own names (``setup``:
    the name of the setup)."""
    labels = tuple(command_label(name, setup) for name in env.names)
    return plot_envelope_maps(_plain(env), path, measured=measured, labels=labels)


def envelope_section(env) -> list[str]:
    """Markdown lines: what the envelope figure shows and the largest values."""
    lines = ["## Envelope after compensation", "",
             "How well the calibrated gimbal will point everywhere it can go: the half-width "
             "of the 95 % band of the predicted error over the envelope "
             f"({env.names[0]} {env.first_deg[0]:g}..{env.first_deg[-1]:g}°, {env.names[1]} "
             f"{env.second_deg[0]:g}..{env.second_deg[-1]:g}°), from the fitted covariance "
             "by linear propagation (the posterior draws for a posterior). For a grid the "
             "map spans twice the measured poses: beyond them it is an extrapolation of "
             "the model.", ""]  # fmt: skip
    for ch in ("az", "el"):
        top = env.largest[ch]
        where = ", ".join(f"{k.removesuffix('_deg')} = {v:g}°" for k, v in top.items()
                          if k.endswith("_deg"))  # fmt: skip
        lines.append(f"- {_NAMES[ch]}: largest {top['half_width95_arcsec']:.3g} arcsec ({where})")
    return [*lines, ""]
