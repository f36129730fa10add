"""Every ``isp-jax`` command as a library workflow: one module per command, each with one
entry point ``run(...)`` taking the command's options as keyword arguments (the CLI's
defaults) and returning a frozen :class:`~isp_jax.workflows.result.WorkflowResult`
(``to_json()``, ``write(out)``, ``summary(out)``, ``failure(out)``).

    >>> from isp_jax import workflows
    >>> result = workflows.design.run(n_poses=12)      # doctest: +SKIP
    >>> result.write("design_out")                      # doctest: +SKIP

The CLI (:mod:`isp_jax.cli`) parses, calls one workflow, writes through it and prints its
summary; ``isp_jax.calibrate`` stays the fit workflow (:mod:`isp_jax.workflows.fit`).
Submodules load on first use (PEP 562), so ``import isp_jax.workflows`` is cheap.
"""

from __future__ import annotations

import importlib

__all__ = [
    "apply",
    "compare",
    "correct",
    "design",
    "export",
    "fit",
    "fit_nights",
    "predict",
    "sample",
    "sample_nights",
    "simulate",
    "sweep",
    "validate",
]


def __getattr__(name: str):
    if name in __all__:
        module = importlib.import_module(f"{__name__}.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
