"""The ``isp-jax design`` workflow: plan the poses that identify an error model best.

:func:`run` takes the command's options as keywords (the CLI's defaults), plans with
:func:`isp_jax.design.design` (or :func:`isp_jax.design.smallest_design` with
``target_arcsec``) and returns a :class:`DesignResult`, whose folder is
:func:`isp_jax.report.design_report.render_design`'s. NOT TRUSTED (exit 3) when the plan
leaves a term undetermined.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax._textfile import read_user_text
from isp_jax.apply.model import load_model
from isp_jax.data import load_input, sniff_format
from isp_jax.design import robust
from isp_jax.design.plan import Design, candidate_poses, design, smallest_design
from isp_jax.errors import InputError, NotTrustedError
from isp_jax.kinds import MOUNTS, default_kind, get_kind
from isp_jax.report.design_report import render_design
from isp_jax.report.summary import design_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["DesignResult", "run"]

#: the largest N tried by ``target_arcsec`` when ``n_poses`` is not given
MAX_TRIED_POSES = 200


@dataclass(frozen=True)
class DesignResult(WorkflowResult):
    """A plan (:class:`isp_jax.design.plan.Design`) and its candidate poses (the readable
    envelope the report shades)."""

    command: ClassVar[str] = "design"
    design: Design
    candidates: tuple[np.ndarray, np.ndarray]

    def to_json(self) -> dict:
        """``design.json``."""
        return self.design.to_json()

    def render(self, folder: Path) -> None:
        render_design(self.design, folder, candidates=self.candidates)

    def summary(self, out: Path | None = None) -> dict:
        return design_summary(self.to_json(), out)

    def failure(self, out: Path | None = None) -> Exception | None:
        if self.to_json()["verdict"]["trusted"]:
            return None
        where = f"; it is written to {out}" if out is not None else ""
        return NotTrustedError(f"the plan is NOT TRUSTED (the reason above){where}")


def _given(given, setup, model: str):
    """The poses already measured: a Grid or PointingRun as given, or read from a path
    (InputError when it is not of the kind planned: poses of a setup, or stars)."""
    if given is None or not isinstance(given, str | os.PathLike):
        return given
    kind = get_kind(model)
    on_sky = not kind.needs_setup or str(setup) in MOUNTS  # a telescope's stars, not poses
    text = read_user_text(Path(given), "a grid or a pointing run", latin1_fallback=True)
    is_grid = sniff_format(text) == "grid"
    if is_grid == on_sky:  # the measured poses must be of the kind planned
        shown = "a grid of poses" if is_grid else "a pointing run"
        wanted = "a pointing run" if on_sky else f"a grid of the {setup} setup"
        raise InputError(f"--given is {shown}; this design plans {wanted}", path=given)
    source = load_input(given, setup=setup if kind.needs_setup else kind.default_setup)
    if (source.source_kind == "grid") != is_grid:
        raise InputError(f"--given is not {'a grid' if is_grid else 'a pointing run'}",
                         path=given)  # fmt: skip
    return source


def _constraints(*, prior, from_model, prior_arcsec, resolution_deg, exclude, given):
    """The rig's limits and the prior (:class:`isp_jax.design.robust.Constraints`), or a
    function of the free terms' names giving them; None when there are none."""
    boxes = tuple(robust.parse_exclude(e) for e in exclude)
    res = resolution_deg
    if res is not None and not (isinstance(res, int | float) and 0 < res < 90):
        raise InputError(f"--resolution-deg {res!r} must be a positive number of degrees")
    if from_model is not None and given is None:
        raise InputError("--from MODEL plans the next poses after the --given ones: give "
                         "--given MEASURED.csv (the poses MODEL was fitted to)")  # fmt: skip
    if prior is not None and (from_model is not None or prior_arcsec is not None):
        raise InputError("give one prior: --prior, --from or --prior-arcsec")
    source = prior if prior is not None else from_model
    if source is None and prior_arcsec is None:
        if res is None and not boxes:
            return None
        return robust.Constraints(resolution_deg=res, exclude=boxes)
    if source is not None:
        saved = load_model(source) if isinstance(source, str | os.PathLike) else source

        def prior_of(names):
            return robust.prior_from_model(saved, names)
    else:

        def prior_of(names):
            return robust.prior_from_arcsec(prior_arcsec, names)

    return lambda names: robust.Constraints(prior_of(names), res, boxes)


def _check(options: dict) -> None:
    """The numeric keywords against :data:`isp_jax._arguments.BOUNDS` (as the CLI's flags)."""
    for dest, value in options.items():
        check_option(dest, value, command="design", name="--" + dest.replace("_", "-"))


def run(
    *,
    setup=None,
    model: str | None = None,
    free=None,
    n_poses: int | None = None,
    envelope=None,
    noise_arcsec: float = 1.0,
    criterion="D",
    min_spacing: float = 0.0,
    require_arcsec: float | None = None,
    check_poses: int = 0,
    given=None,
    target_arcsec: float | None = None,
    prior=None,
    from_model=None,
    prior_arcsec: float | None = None,
    resolution_deg: float | None = None,
    exclude=(),
    restarts: int = 6,
    seed: int = 0,
) -> DesignResult:
    """Plan the poses (the options of ``isp-jax design``, by their ``dest``; ``given`` a
    path or a Grid/PointingRun, ``prior``/``from_model`` a path or a loaded model).

    Raises:
        InputError: an option out of bounds or inconsistent (nothing computed).
    """
    _check({"n_poses": n_poses, "noise_arcsec": noise_arcsec, "min_spacing": min_spacing,
            "require_arcsec": require_arcsec, "check_poses": check_poses,
            "target_arcsec": target_arcsec, "restarts": restarts, "seed": seed})  # fmt: skip
    model = model or default_kind("grid").name
    setup = setup or get_kind(model).default_setup
    if target_arcsec is None and n_poses is None:
        raise InputError("give --n-poses N (or --target-arcsec T to find the smallest N)")
    limits = _constraints(prior=prior, from_model=from_model, prior_arcsec=prior_arcsec,
                          resolution_deg=resolution_deg, exclude=exclude, given=given)  # fmt: skip
    kwargs = dict(
        setup=setup,
        model=model,
        free=free,
        envelope=envelope,
        noise_arcsec=noise_arcsec,
        criterion=criterion.upper() if isinstance(criterion, str) else criterion,
        min_spacing_deg=min_spacing,
        given=_given(given, setup, model),
        restarts=restarts,
        seed=seed,
        constraints=limits,
        check_poses=check_poses,
    )
    if target_arcsec is not None:
        d = smallest_design(target_arcsec, max_poses=n_poses or MAX_TRIED_POSES, **kwargs)
    else:
        d = design(n_poses=n_poses, **kwargs)
    d = replace(d, require_arcsec=require_arcsec)
    candidates = candidate_poses(d.dm, d.envelope, constraints=d.constraints)
    return DesignResult(d, candidates)
