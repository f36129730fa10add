"""The io layer: the input formats as reader objects and their registry
(:mod:`~isp_jax.io.formats`: ``INPUT_FORMATS``, ``load_input``), the :class:`Source`
protocol of what is read (:mod:`~isp_jax.io.source`), grids of poses
(:mod:`~isp_jax.io.grid`, their CSV format :mod:`~isp_jax.io.grid_csv`), TPOINT runs
(:mod:`~isp_jax.io.tpoint_file`, ``read_tpoint``), the MMT's raw mount logs
(:mod:`~isp_jax.io.mmt_log`), TPOINT model files (:mod:`~isp_jax.io.modfile`, ``.mod``)
and katpoint's (:mod:`~isp_jax.io.katpoint`). They import only the base and models
layers; :mod:`isp_jax.data` gathers the grids' public names. The names below are loaded
on first use (PEP 562).
"""

from __future__ import annotations

from isp_jax._lazy import lazy_exports

# public name -> module that defines it
_LAZY = {
    "PointingRun": "isp_jax.io.tpoint_file",
    "read_tpoint": "isp_jax.io.tpoint_file",
    "south_to_north_azimuth": "isp_jax.io.tpoint_file",
    "north_to_south_azimuth": "isp_jax.io.tpoint_file",
    "INPUT_FORMATS": "isp_jax.io.formats",
    "load_input": "isp_jax.io.formats",
    "sniff_format": "isp_jax.io.formats",
    "Source": "isp_jax.io.source",
}

__all__ = list(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
