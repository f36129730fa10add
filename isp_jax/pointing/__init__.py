"""Telescope pointing runs as problems, in the problem layer.

An alt-azimuth mount is the same two-axis gimbal as an ISP, measured on stars
instead of an autocollimator. Azimuth is counted from North through East here
(clockwise seen from above); TPOINT files count it from South through East and
are converted once, on reading (``A_N = 180 deg - A_S``, :mod:`isp_jax.io.tpoint_file`).

:mod:`~isp_jax.pointing.refresh` (``refresh_problem``: a model refreshed on a new night),
:mod:`~isp_jax.pointing.offsets` (a constant offset between a model and a run) and
:mod:`~isp_jax.pointing.sky_statistics`. The problems themselves are built by the model kinds
(:mod:`isp_jax.kinds`: a run's residual layout is :mod:`~isp_jax.kinds.run`, the mounts'
kinematic models and their TPOINT mappings :mod:`~isp_jax.kinds.mounts`); this package
builds on them, never the reverse. TPOINT files are read in :mod:`isp_jax.io`, TPOINT's
term formulas live in :mod:`isp_jax.models.tpoint` and the term selection and several
nights in :mod:`isp_jax.selection`.

The names below are loaded on first use (PEP 562), so that importing one
module of the package does not import the others.
"""

from __future__ import annotations

from isp_jax._lazy import lazy_exports

# public name -> module that defines it
_LAZY = {
    "tpoint_problem": "isp_jax.kinds.tpoint",
    "run_problem": "isp_jax.kinds.run",
    "refresh_problem": "isp_jax.pointing.refresh",
    "altaz_kinematic_problem": "isp_jax.kinds.kinematic",
    "to_tpoint": "isp_jax.kinds.mounts.altaz",
    "equat_kinematic_problem": "isp_jax.kinds.kinematic",
    "sky_stats": "isp_jax.pointing.sky_statistics",
}

__all__ = list(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
