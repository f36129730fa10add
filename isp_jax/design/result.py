"""The result of a design: :class:`Design` (the plan and what it will deliver) and the
:class:`Evaluation` of one pose set, with ``design.json`` (:meth:`Design.to_json`) and the
verdict by the fit's own rule (:meth:`Design.verdict`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from isp_jax.data import Grid
from isp_jax.design.model import DesignModel, Envelope
from isp_jax.information.identifiability import determined
from isp_jax.outputs import json_number, strict_json

__all__ = ["Evaluation", "Design"]


@dataclass(frozen=True)
class Evaluation:
    """The predicted quality of one pose set (given poses included).

    Attributes:
        n_poses: poses of the set (not counting given ones).
        first_rad, second_rad: its envelope commands.
        stderr_arcsec: term -> predicted standard error (``inf`` if not identifiable).
        criterion_value: the criterion (to be minimised).
        max_error_arcsec: the largest predicted pointing error (1σ) over the envelope
            after compensation (G's square root).
        observability: O1 to O5 and the condition number.
    """

    n_poses: int
    first_rad: np.ndarray
    second_rad: np.ndarray
    stderr_arcsec: dict[str, float]
    criterion_value: float
    max_error_arcsec: float
    observability: dict[str, float]

    def to_json(self) -> dict:
        return {
            "n_poses": self.n_poses,
            "predicted_stderr_arcsec": strict_json(self.stderr_arcsec),
            "criterion_value": json_number(self.criterion_value),
            "max_predicted_error_arcsec": json_number(self.max_error_arcsec),
            "observability": strict_json(self.observability),
        }


@dataclass(frozen=True)
class Design:
    """A measurement plan and what it will deliver (see :func:`design`).

    Attributes:
        dm: the model (setup, terms, noise).
        criterion: the criterion's name (a key of :data:`~isp_jax.design.criteria.CRITERIA`).
        envelope: the box of the envelope commands.
        result: the plan's :class:`Evaluation` (given poses included).
        baselines: ``"paper_grid"`` and ``"uniform"`` -> :class:`Evaluation` or ``None``
            (the paper's poses outside the envelope).
        exchange_value: the criterion after the exchange, before the refinement.
        refined: whether the gradient refinement improved on the exchange.
        min_spacing_deg: the minimum distance between poses.
        given_first_rad, given_second_rad: the poses already measured.
        n_candidates: size of the candidate set.
        target_arcsec: the target of :func:`smallest_design`, if any.
        check_first_rad, check_second_rad: the check poses among the plan's
            (``check_poses``: spread over the envelope away from the optimal ones, for the
            lack-of-fit test; empty by default).
    """

    dm: DesignModel
    criterion: str
    envelope: Envelope
    result: Evaluation
    baselines: dict[str, Evaluation | None]
    exchange_value: float
    refined: bool
    min_spacing_deg: float
    given_first_rad: np.ndarray
    given_second_rad: np.ndarray
    n_candidates: int
    target_arcsec: float | None = None
    history: list = field(default_factory=list)
    constraints: object = None
    prior_value: float | None = None
    prior_value_check: float | None = None
    #: what the exchange minimised with a prior: the criterion's mean over the prior's
    #: draws (``"mean_criterion"``, D and A) or the criterion of the mean information
    #: (``"criterion_of_mean_information"``, E and G)
    prior_objective: str | None = None
    #: the determined rule's scale of the verdict (None: the fit's default, 60 arcsec)
    require_arcsec: float | None = None
    check_first_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    check_second_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def verdict(self) -> dict:
        """Whether the plan will determine every free term by the fit's own rule
        (:func:`isp_jax.information.identifiability.determined`, 60 arcsec): ``{"trusted",
        "reasons", "text"}``, as a fit's."""
        names = list(self.result.stderr_arcsec)
        errors = [self.result.stderr_arcsec[n] for n in names]
        det = determined(names, ["arcsec"] * len(names), errors,
                         require_arcsec=self.require_arcsec)  # fmt: skip
        if det.all_determined:
            return {"trusted": True, "reasons": [], "text": det.text()}
        terms = ", ".join(f"{n} ± {e:.3g} arcsec" if np.isfinite(e) else f"{n} (no error)"
                          for n, e in det.undetermined.items())  # fmt: skip
        reason = (f"measured with {self.dm.noise_arcsec:g} arcsec of noise, the plan leaves "
                  f"{len(det.undetermined)} of {len(det.judged)} free terms undetermined by "
                  f"the fit's rule ({det.scale_text()}): {terms}; plan more poses, a wider "
                  "envelope, or free fewer terms")  # fmt: skip
        return {"trusted": False, "reasons": [reason], "text": det.text()}

    @property
    def names(self) -> tuple[str, ...]:
        return self.dm.names

    @property
    def first_rad(self) -> np.ndarray:
        return self.result.first_rad

    @property
    def second_rad(self) -> np.ndarray:
        return self.result.second_rad

    def grid(self):
        """The plan as a :class:`~isp_jax.data.Grid` with empty (NaN) readouts."""
        nan = np.full(self.result.n_poses, np.nan)
        readouts = {f"readout_{c}": nan for c in ("az", "el")}
        return Grid.from_poses(
            self.dm.setup, self.first_rad, self.second_rad, **readouts, source="design"
        )

    def to_json(self) -> dict:
        """``design.json``: the issue's fields plus the provenance of the plan."""
        envelope = dict(
            zip(
                self.dm.setup.envelope,
                (self.envelope.first_deg, self.envelope.second_deg),
                strict=True,
            )
        )
        return {
            "criterion": self.criterion,
            "free": list(self.names),
            "n_poses": self.result.n_poses,
            "predicted_stderr_arcsec": strict_json(self.result.stderr_arcsec),
            "observability": strict_json(self.result.observability),
            "baselines": {k: (v.to_json() if v else None) for k, v in self.baselines.items()},
            "criterion_value": json_number(self.result.criterion_value),
            "max_predicted_error_arcsec": json_number(self.result.max_error_arcsec),
            "exchange_criterion_value": json_number(self.exchange_value),
            "refined": self.refined,
            "model": self.dm.model,
            "setup": self.dm.setup.name,
            "setup_definition": self.dm.setup.to_dict(),
            "noise_arcsec": self.dm.noise_arcsec,
            "channels": list(self.dm.channels),
            "envelope_deg": {k: list(v) for k, v in envelope.items()},
            "min_spacing_deg": self.min_spacing_deg,
            "n_candidates": self.n_candidates,
            "n_given": int(self.given_first_rad.size),
            "target_arcsec": self.target_arcsec,
            "constraints": None if self.constraints is None else self.constraints.to_json(),
            "prior_criterion_value": None
            if self.prior_value is None
            else json_number(self.prior_value),
            "prior_criterion_value_check": None
            if self.prior_value_check is None
            else json_number(self.prior_value_check),
            "prior_objective": self.prior_objective,
            "poses_deg": {
                self.dm.setup.envelope[0]: np.degrees(self.first_rad).tolist(),
                self.dm.setup.envelope[1]: np.degrees(self.second_rad).tolist(),
            },
            "verdict": self.verdict(),
            "n_check_poses": int(self.check_first_rad.size),
            "check_poses_deg": {
                self.dm.setup.envelope[0]: np.degrees(self.check_first_rad).tolist(),
                self.dm.setup.envelope[1]: np.degrees(self.check_second_rad).tolist(),
            },
        }
