"""Calibration design: choose the poses that identify an error model best.

- :mod:`~isp_jax.design.criteria`: the criteria D, A, E, G as objects (the registry
  ``CRITERIA``) and the observability indices O1 to O5;
- :mod:`~isp_jax.design.model`: the model's Jacobian rows at any pose, the envelope;
- :mod:`~isp_jax.design.candidates`: the candidate poses, their information and distances;
- :mod:`~isp_jax.design.exchange`: the modified Fedorov exchange over a candidate set;
- :mod:`~isp_jax.design.bayesian`: the criterion averaged over a prior's draws, its swaps;
- :mod:`~isp_jax.design.robust`: a prior on the errors, the rig's limits, a measuring order;
- :mod:`~isp_jax.design.refine`: gradient refinement of the pose angles, vmapped;
- :mod:`~isp_jax.design.setting`: what the designs of one setup and envelope share;
- :mod:`~isp_jax.design.search`: exchange from several starts, then the refinement;
- :mod:`~isp_jax.design.evaluation`: a pose set's predicted errors, the baselines;
- :mod:`~isp_jax.design.result`: ``Design`` and ``Evaluation``, ``design.json``;
- :mod:`~isp_jax.design.plan`: ``design(...) -> Design``, the smallest N.

The names below are loaded on first use (PEP 562).
"""

from __future__ import annotations

from isp_jax._lazy import lazy_exports

_LAZY = {
    "design": "isp_jax.design.plan",
    "smallest_design": "isp_jax.design.plan",
    "evaluate": "isp_jax.design.plan",
    "Design": "isp_jax.design.plan",
    "Evaluation": "isp_jax.design.plan",
    "CRITERIA": "isp_jax.design.criteria",
    "Criterion": "isp_jax.design.criteria",
    "observability": "isp_jax.design.criteria",
}

__all__ = list(_LAZY)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
