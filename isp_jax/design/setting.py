"""What every design of one setup, model, envelope and given poses shares: a :class:`Setting`.

:func:`prepare` makes it once (:func:`isp_jax.design.plan.smallest_design` reuses it for
every number of poses it tries): the setup of the model kind, the envelope (a TPOINT
design's default: :data:`TPOINT_ENVELOPE`), the :class:`~isp_jax.design.model.DesignModel`
of the candidate poses, the :class:`Given` poses already measured and the
:class:`~isp_jax.design.candidates.Candidates`, with the prior's draws when the
constraints have a prior (:mod:`isp_jax.design.robust`). Constraints given as a function
of the free terms' names (a prior needs them) are made here, once those names are known.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from isp_jax.design.bayesian import PriorDraws
from isp_jax.design.candidates import Candidates, candidate_poses, mesh
from isp_jax.design.model import DesignModel, Envelope, design_model, parse_envelope
from isp_jax.design.robust import Constraints, prior_rows
from isp_jax.kinds import get_kind

__all__ = ["Given", "Setting", "prepare", "TPOINT_ENVELOPE"]

#: the default envelope of a TPOINT design: stars above the horizon (TX = cot E) and below
#: the zenith (where azimuth is undefined), degrees
TPOINT_ENVELOPE = "-180:180,15:85"


@dataclass(frozen=True, eq=False)
class Given:
    """The measured poses of a grid or run to augment: their envelope commands (rad)
    ``(n,)``, their measured readouts ``mask`` ``(n, channels)`` and whitened rows
    ``(n, channels, p)`` (None when there are none); poses with no readout left out."""

    first: np.ndarray
    second: np.ndarray
    mask: np.ndarray
    rows: np.ndarray | None

    @classmethod
    def of(cls, dm: DesignModel, source) -> Given:
        """The measured poses of ``source`` (a :class:`~isp_jax.data.Grid`, a pointing run,
        or None)."""
        if source is None:
            return cls(np.zeros(0), np.zeros(0), np.ones((0, len(dm.channels)), dtype=bool), None)
        if source.source_kind == "grid":
            first, second = (source.command(c) for c in dm.setup.envelope)
        else:
            first, second = source.obs_az, source.obs_el
        mask = source.used_readouts(dm.channels)
        used = mask.any(axis=1)
        first, second, mask = first[used], second[used], mask[used]
        rows = dm.numpy_rows(first, second) * mask[..., None] if first.size else None
        return cls(first, second, mask, rows)

    @property
    def poses(self) -> np.ndarray:
        """``(n, 2)``: the envelope commands (rad)."""
        return np.stack([self.first, self.second], axis=1)

    def information_at(self, dm: DesignModel, thetas) -> np.ndarray:
        """The given poses' information at each truth ``thetas`` (arcsec): ``(S, p, p)``."""
        if not np.size(self.first):
            return np.zeros((len(thetas), len(dm.names), len(dm.names)))
        rows = prior_rows(dm, thetas, self.first, self.second) * self.mask[None, ..., None]
        return np.einsum("skcp,skcq->spq", rows, rows)


@dataclass(frozen=True, eq=False)
class Setting:
    """The model, envelope, candidates, given poses and constraints of a design."""

    dm: DesignModel
    envelope: Envelope
    candidates: Candidates
    given: Given
    constraints: Constraints | None


def prepare(setup, model, free, noise_arcsec, envelope, given, constraints=None) -> Setting:
    """The :class:`Setting` of :func:`isp_jax.design.plan.design`'s arguments of these names."""
    setup = get_kind(model).design_setup(setup)
    if envelope is None and get_kind(model).tpoint_names:
        envelope = TPOINT_ENVELOPE  # stars: the joint's -90..90 holds the horizon (TX infinite)
    env = envelope if isinstance(envelope, Envelope) else parse_envelope(envelope, setup)
    probe = design_model(setup, model, free, noise_arcsec, *mesh(env.lo_rad, env.hi_rad, 9))
    make = constraints if callable(constraints) else None  # a prior needs the free terms
    if make is not None:
        first = make(probe.names)
        plain = replace(first, prior=None)
        dm0 = design_model(setup, model, free, noise_arcsec,
                           *candidate_poses(probe, env, constraints=plain))  # fmt: skip
        constraints = make(dm0.names)
        probe = dm0
    cand_f, cand_s = candidate_poses(probe, env, constraints=constraints)
    dm = design_model(setup, model, free, noise_arcsec, cand_f, cand_s)
    if make is not None and dm.names != probe.names:
        constraints = make(dm.names)
    measured = Given.of(dm, given)
    cand = Candidates.of(cand_f, cand_s, dm.numpy_rows(cand_f, cand_s), given_first=measured.first,
                         given_second=measured.second, given_rows=measured.rows)  # fmt: skip
    if constraints is not None and constraints.prior is not None:
        thetas = constraints.prior.draw_set()
        draws = PriorDraws.of(prior_rows(dm, thetas, cand.first, cand.second),
                              measured.information_at(dm, thetas))  # fmt: skip
        cand = cand.with_prior(draws)
    return Setting(dm, env, cand, measured, constraints)
