"""Designs that stay measurable on a real gimbal: a prior on the errors, practical limits.

A plan made at zero errors puts poses at the edge of the autocollimator's ±5° field,
and real error terms (an 820″ zero offset) push their readouts out. :class:`Constraints`
holds what a real rig imposes, and :func:`allowed` applies it to candidate poses:

- a **prior** on the free terms (:class:`Prior`): ``box`` (every term within ``±S``
  arcsec, ``--prior-arcsec S``) or ``gaussian`` (a saved calibration's values and
  covariance, ``--prior MODEL``). A pose is kept when its readout stays inside the field
  for every truth of the prior: to first order the readout at errors ``θ`` is
  ``r(θ) = r(0) - σ J θ`` (``J`` the whitened Jacobian rows of
  :meth:`~isp_jax.design.model.DesignModel.rows`, whose residual is observed minus
  model), so the worst case over the box is ``|r(0)| + σ Σ_i |J_i| S`` and over the
  Gaussian ``|r(μ)| + z sqrt(σ² J C Jᵀ)`` with ``z`` = :data:`Z_GAUSSIAN` (a
  probability :data:`P_GAUSSIAN` per pose and channel). The Monte Carlo of the tests
  checks the exact chain;
- every joint's ``range_deg`` of the setup at the pose (the platform's defaulted
  commands included), not only the two envelope commands';
- excluded boxes of the two envelope commands (``--exclude A0:A1,B0:B1``);
- a **resolution** (``--resolution-deg R``): the candidates lie on multiples of ``R``
  (the written angles are those), and the refinement, which moves poses off the
  lattice, is not run; azimuth-like ``-180°`` and ``+180°`` are one pose.

The criterion is averaged over the prior (a Bayesian design, :mod:`isp_jax.design.bayesian`):
the candidates' whitened rows are evaluated at a fixed set of :data:`N_PRIOR_DRAWS` truths
(:func:`prior_rows`, on :meth:`Prior.draw_set`: antithetic pairs ``θ`` and ``2μ - θ`` of
pseudo-random draws, seed 0), and the exchange minimises the mean of the D or A criterion
over them, ``E[φ(M(θ))]``; for E and G it minimises the criterion of the mean information
``φ(E[M])`` (the first-order approximation, since ``log det E[M] >= E[log det M]``).
:func:`prior_criterion` is that mean for a design: the optimised objective on the same
draws, and a check on :data:`N_CHECK_DRAWS` independent draws (seed 1).

:func:`slew_order` orders the poses for measuring: nearest neighbour then 2-opt on the
slew time, the largest change of any joint's command (all joints move at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from isp_jax.data import MAX_READOUT_DEG
from isp_jax.design.bayesian import objective
from isp_jax.design.criteria import Criterion
from isp_jax.errors import InputError
from isp_jax.models import chain

__all__ = ["Prior", "Constraints", "prior_from_arcsec", "prior_from_model", "parse_exclude",
           "allowed", "dedupe_azimuth", "prior_rows", "prior_criterion", "slew_order",
           "path_length", "snap",
           "Z_GAUSSIAN", "P_GAUSSIAN", "N_PRIOR_DRAWS", "N_CHECK_DRAWS"]  # fmt: skip

Z_GAUSSIAN = 3.0
P_GAUSSIAN = 0.9973
#: truths of the prior the exchange averages the criterion over (antithetic pairs)
N_PRIOR_DRAWS = 32
#: independent truths on which the averaged criterion of the result is checked
N_CHECK_DRAWS = 256


@dataclass(frozen=True)
class Prior:
    """A prior on the free terms (arcsec): ``box`` (``mean ± half``) or ``gaussian``."""

    kind: str
    names: tuple[str, ...]
    mean: np.ndarray
    half: np.ndarray | None = None
    covariance: np.ndarray | None = None
    source: str = ""

    def draws(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, p)`` truths drawn from the prior (uniform in a box)."""
        rng = np.random.default_rng(seed)
        if self.kind == "box":
            return self.mean + rng.uniform(-1.0, 1.0, (n, self.mean.size)) * self.half
        return rng.multivariate_normal(self.mean, self.covariance, size=n)

    def draw_set(self, n: int = N_PRIOR_DRAWS, seed: int = 0) -> np.ndarray:
        """``(n, p)``: :meth:`draws` of ``n // 2`` truths and their mirror images ``2μ - θ``
        (antithetic pairs: the set's mean is the prior's, odd-order terms cancel)."""
        half = self.draws(n // 2, seed)
        return np.concatenate([half, 2.0 * self.mean - half])

    def to_json(self) -> dict:
        out = {"kind": self.kind, "source": self.source,
               "mean_arcsec": dict(zip(self.names, self.mean.tolist(), strict=True))}  # fmt: skip
        if self.kind == "box":
            out["half_width_arcsec"] = dict(zip(self.names, self.half.tolist(), strict=True))
        else:
            sd = np.sqrt(np.diag(self.covariance))
            out["sd_arcsec"] = dict(zip(self.names, sd.tolist(), strict=True))
            out["z"], out["probability_per_pose"] = Z_GAUSSIAN, P_GAUSSIAN
        return out


def prior_from_arcsec(value, names) -> Prior:
    """Every free term within ``±value`` arcsec."""
    try:
        s = float(value)
    except (TypeError, ValueError):
        raise InputError(f"prior_arcsec={value!r} is not a number (arcsec)") from None
    if not (math.isfinite(s) and s > 0):
        raise InputError(f"prior_arcsec={value!r} must be a positive number (arcsec)")
    p = len(names)
    return Prior("box", tuple(names), np.zeros(p), np.full(p, s), source=f"+-{s:g} arcsec")


def prior_from_model(model, names) -> Prior:
    """A saved calibration's values and covariance on the design's free terms (a term it
    does not have: mean 0; its covariance missing: InputError)."""
    if model.covariance is None:
        raise InputError("the prior model has no covariance of its free terms")
    terms = model.terms
    mean = np.array([terms.get(n, 0.0) for n in names])
    index = {n: i for i, n in enumerate(model.names)}
    cov = np.zeros((len(names), len(names)))
    for a, na in enumerate(names):
        for b, nb in enumerate(names):
            if na in index and nb in index:
                cov[a, b] = model.covariance[index[na], index[nb]]
    missing = [n for n in names if n not in index]
    if missing:
        raise InputError(f"the prior model does not estimate {', '.join(missing)}: free them "
                         "there, or use --prior-arcsec")  # fmt: skip
    return Prior("gaussian", tuple(names), mean, covariance=cov,
                 source=str(model.provenance.get("source", "model")))  # fmt: skip


def parse_exclude(spec: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``"A0:A1,B0:B1"`` (degrees) -> the excluded box."""
    try:
        parts = [tuple(float(x) for x in p.split(":")) for p in str(spec).split(",")]
        (a0, a1), (b0, b1) = parts
    except ValueError:
        raise InputError(f"exclude {spec!r}: expected A0:A1,B0:B1 (degrees)") from None
    if not (a0 < a1 and b0 < b1):
        raise InputError(f"exclude {spec!r}: needs A0 < A1 and B0 < B1")
    return (a0, a1), (b0, b1)


@dataclass(frozen=True)
class Constraints:
    """What a rig imposes on the poses (module docstring)."""

    prior: Prior | None = None
    resolution_deg: float | None = None
    exclude: tuple = ()
    field_deg: float = MAX_READOUT_DEG
    notes: list = field(default_factory=list)

    @property
    def active(self) -> bool:
        return self.prior is not None or self.resolution_deg is not None or bool(self.exclude)

    def to_json(self) -> dict:
        return {"prior": None if self.prior is None else self.prior.to_json(),
                "resolution_deg": self.resolution_deg,
                "exclude_deg": [list(map(list, box)) for box in self.exclude],
                "field_deg": self.field_deg, "joint_ranges": "every joint's range_deg"}  # fmt: skip


def snap(values_rad, resolution_deg) -> np.ndarray:
    """Angles rounded to multiples of ``resolution_deg`` (radians in and out)."""
    deg = np.round(np.degrees(values_rad) / resolution_deg) * resolution_deg
    return np.deg2rad(np.round(deg, 10))


def _joint_ranges_ok(setup, first, second) -> np.ndarray:
    commands = setup.pose_commands(first, second)
    ok = np.ones(np.shape(first), dtype=bool)
    for joint in setup.joints:
        lo, hi = joint.range_deg
        deg = np.degrees(np.asarray(commands[joint.command]))
        ok &= (deg >= lo - 1e-9) & (deg <= hi + 1e-9)
    return ok


def _margin_deg(dm, prior: Prior, first, second) -> np.ndarray:
    """``(n, 2)``: the worst readout over the prior (degrees), per channel (module docstring)."""
    rows = dm.numpy_rows(first, second) * dm.noise_arcsec  # (n, channels, p): arcsec/arcsec
    az, el = (np.degrees(np.asarray(r)) for r in
              chain.readout(dm.setup, {}, dm.setup.pose_commands(first, second)))  # fmt: skip
    r0 = {"az": az, "el": el}
    out = []
    for c, ch in enumerate(dm.channels):
        j = rows[:, c, :]
        if prior.kind == "box":
            centre = r0[ch] - (j @ prior.mean) / 3600.0
            spread = np.abs(j) @ prior.half / 3600.0
        else:
            centre = r0[ch] - (j @ prior.mean) / 3600.0
            spread = Z_GAUSSIAN * np.sqrt(np.einsum("np,pq,nq->n", j, prior.covariance, j)) / 3600
        out.append(np.abs(centre) + spread)
    # a channel not measured still has to be read: both readouts come from one image
    for ch in ("az", "el"):
        if ch not in dm.channels:
            out.append(np.abs(r0[ch]))
    return np.stack(out, axis=1)


def allowed(dm, constraints: Constraints, first, second) -> np.ndarray:
    """True where a candidate pose meets ``constraints`` (module docstring)."""
    first, second = np.asarray(first, float), np.asarray(second, float)
    ok = _joint_ranges_ok(dm.setup, first, second)
    for (a0, a1), (b0, b1) in constraints.exclude:
        a, b = np.degrees(first), np.degrees(second)
        ok &= ~((a >= a0) & (a <= a1) & (b >= b0) & (b <= b1))
    if constraints.prior is not None and dm.setup.target == "mirror" and ok.any():
        worst = np.full(first.shape, np.inf)
        worst[ok] = _margin_deg(dm, constraints.prior, first[ok], second[ok]).max(axis=1)
        ok &= worst <= constraints.field_deg
    return ok


def dedupe_azimuth(first, second) -> np.ndarray:
    """Indices of the poses left when azimuth-like ``±180°`` copies count once."""
    key = np.round(np.stack([(np.degrees(first) + 180.0) % 360.0, np.degrees(second)], 1), 7)
    _, keep = np.unique(key, axis=0, return_index=True)
    return np.sort(keep)


def prior_rows(dm, thetas, first, second) -> np.ndarray:
    """``(len(thetas), n, channels, p)``: the whitened rows of poses ``first, second`` at
    each truth ``thetas`` (arcsec, ``(S, p)``)."""
    return dm.numpy_rows_at(thetas, first, second)


def prior_criterion(criterion: Criterion, rows_draws: np.ndarray, given_draws, sens) -> float:
    """``E[criterion]`` over the draws of a design's rows ``(S, n, c, p)``, the given poses'
    information at the same draws ``(S, p, p)`` (or one ``(p, p)`` for all) added."""
    info = np.asarray(given_draws) + np.einsum("skcp,skcq->spq", rows_draws, rows_draws)
    return objective(criterion, info, sens)


def slew_order(setup, first, second) -> np.ndarray:
    """A measurement order of the poses (indices): nearest neighbour from the pose nearest
    the home pose (all commands 0), then 2-opt, on the slew time (module docstring)."""
    commands = setup.pose_commands(np.asarray(first), np.asarray(second))
    pts = np.degrees(np.stack([np.asarray(commands[c]) for c in setup.commands], axis=1))
    n = len(pts)
    if n < 3:
        return np.arange(n)
    dist = np.max(np.abs(pts[:, None, :] - pts[None, :, :]), axis=-1)
    home = np.max(np.abs(pts), axis=1)
    tour = [int(np.argmin(home))]
    left = set(range(n)) - set(tour)
    while left:
        last = tour[-1]
        nxt = min(left, key=lambda k: dist[last, k])
        tour.append(nxt)
        left.remove(nxt)
    tour = np.asarray(tour)
    improved = True
    while improved:  # 2-opt: reverse tour[i..j] when that shortens the open path
        improved = False
        for i in range(1, n - 1):
            a, b = tour[i - 1], tour[i]
            js = np.arange(i + 1, n)
            tj, has_next = tour[js], js < n - 1
            nx = tour[np.minimum(js + 1, n - 1)]
            old = dist[a, b] + np.where(has_next, dist[tj, nx], 0.0)
            new = dist[a, tj] + np.where(has_next, dist[b, nx], 0.0)
            k = int(np.argmax(old - new))
            if old[k] - new[k] > 1e-9:
                tour[i : js[k] + 1] = tour[i : js[k] + 1][::-1].copy()
                improved = True
    return tour


def path_length(setup, first, second, order) -> float:
    """The slew time of measuring in ``order`` (the sum of the largest joint moves, deg)."""
    commands = setup.pose_commands(np.asarray(first), np.asarray(second))
    pts = np.degrees(np.stack([np.asarray(commands[c]) for c in setup.commands], axis=1))[order]
    return float(np.sum(np.max(np.abs(np.diff(pts, axis=0)), axis=1)))
