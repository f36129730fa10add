"""isp_jax: differentiable calibration of two-axis gimbals in JAX.

The public names, nothing else. Importing the package turns on JAX's float64
(see ``isp_jax._float64`` for the policy and how to opt out of the global
switch) and the compile caches kept across processes (``isp_jax.runtime.persistent``;
``ISP_JAX_CACHE_DIR=off`` or :func:`disable_compile_cache` turn them off): both at
once when JAX is imported already, else when JAX is first imported, by the package or
the user (:mod:`isp_jax.runtime.after_import`). Every name is loaded on first use, so
that ``import isp_jax`` imports neither JAX nor numpy (optimistix, emcee and
matplotlib are imported only by the parts that need them).
"""

from __future__ import annotations

from isp_jax._float64 import enable_global_x64 as _enable_global_x64
from isp_jax._lazy import lazy_exports
from isp_jax._version import __version__
from isp_jax.errors import InputError, NotConvergedError
from isp_jax.runtime.after_import import after_import as _after_import
from isp_jax.runtime.persistent import enable_default_cache as _enable_default_cache

_after_import("jax", _enable_global_x64)
_after_import("jax", _enable_default_cache)

# public name -> module that defines it (loaded lazily, PEP 562)
_LAZY = {
    # the algebra types
    "Octonion": "isp_jax.algebra",
    "Quaternion": "isp_jax.algebra",
    # geometry: eqs 30-33 and the exact decomposition
    "paper_decomposition": "isp_jax.rotation",
    "swing_twist": "isp_jax.rotation",
    "twist_angle": "isp_jax.rotation",
    # models: eq 34 and the exact kinematic chain
    "eta": "isp_jax.models.eta",
    "eta_deg": "isp_jax.models.eta",
    "Joint": "isp_jax.models.setups",
    "Setup": "isp_jax.models.setups",
    "SETUPS": "isp_jax.models.setups",
    "load_setup": "isp_jax.models.setups",
    "readout": "isp_jax.models.chain",
    "simulate_readout": "isp_jax.models.chain",
    "error_names": "isp_jax.models.chain",
    "catalog": "isp_jax.kinds.catalog",
    # data
    "Grid": "isp_jax.data",
    "read_grid": "isp_jax.data",
    "write_grid": "isp_jax.data",
    "load_input": "isp_jax.data",
    "paper_poses": "isp_jax.data",
    "parse_grid_spec": "isp_jax.data",
    "example_grid_path": "isp_jax.data",
    "example_run_path": "isp_jax.data",
    "simulate_grid": "isp_jax.simulate",
    "PointingRun": "isp_jax.io",
    "read_tpoint": "isp_jax.io",
    "read_mmt_log": "isp_jax.io.mmt_log",
    "select_terms": "isp_jax.selection.selection",
    "read_mod": "isp_jax.io.modfile",
    "write_mod": "isp_jax.io.modfile",
    "residual_table": "isp_jax.apply.residuals",
    # units, defined once
    "ARCSEC": "isp_jax.units",
    "wrap_angle": "isp_jax.units",
    # inference
    "fit": "isp_jax.fitting.single",
    "FitResult": "isp_jax.fitting.single",
    "fit_batch": "isp_jax.fitting.batch",
    "BatchFitResult": "isp_jax.fitting.batch",
    "Problem": "isp_jax.problem",
    "build_problem": "isp_jax.build",
    "sample": "isp_jax.bayes",
    "Posterior": "isp_jax.bayes",
    # the workflow of `isp-jax fit`: plan, fit, reject, refit, verdict, result folder
    "calibrate": "isp_jax.workflows.fit",
    "CalibrationResult": "isp_jax.workflows.fit",
    # an interactive session over one pointing run (TPOINT's USE, LOSE, MASK, FIT)
    "PointingSession": "isp_jax.session",
    # using a calibration
    "CalibrationModel": "isp_jax.apply.model",
    "load_model": "isp_jax.apply.model",
    # sweeps
    "sweep_grid": "isp_jax.sweep",
    "sweep_points": "isp_jax.sweep",
    "pose_surface": "isp_jax.sweep",
    # the runtime: caches
    "clear_caches": "isp_jax.runtime.caches",
    "enable_compile_cache": "isp_jax.runtime.persistent",
    "disable_compile_cache": "isp_jax.runtime.persistent",
}

__all__ = [
    "InputError",
    "NotConvergedError",
    "__version__",
    *_LAZY,
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
