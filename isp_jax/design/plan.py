"""``design(...) -> Design``: the measurement plan that identifies an error model best.

Steps (each module says how):

1. the envelope (:mod:`isp_jax.design.model`): a box of the setup's two envelope
   commands, cut to the poses an autocollimator can read (a mirror target); a
   fine candidate grid over it (:func:`candidate_poses`);
2. exchange (:mod:`isp_jax.design.exchange`) from ``restarts`` starts (one greedy,
   the rest random), for criterion D, A, E or G (:mod:`isp_jax.design.criteria`);
3. continuous refinement of all the exchanged designs at once
   (:mod:`isp_jax.design.refine`); a refined design is kept only when it is
   feasible and its exact criterion is better than its start's;
4. the predicted standard errors of the result, and of two baselines in the same
   envelope, by the one rule :func:`isp_jax.information.covariance.uncertainty` with
   ``s² = 1`` and σ the readout noise: the paper's 63 poses (``paper_grid``, when
   they lie in the envelope) and ``N`` poses spread uniformly over it
   (``uniform``: farthest-point sampling of the candidates, a maximin design).

``given`` poses (already measured) enter every information matrix;
``target_arcsec`` searches the smallest ``N`` whose every standard error is at
most the target (:func:`smallest_design`). ``constraints``
(:class:`isp_jax.design.robust.Constraints`: a prior on the errors, a resolution,
excluded boxes; every joint's range always) cut the candidates to the poses that stay
measurable, average the criterion over the prior's draws (D and A; E and G: the
information, :mod:`isp_jax.design.bayesian`), and leave out the refinement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from isp_jax._arguments import BOUNDS
from isp_jax._progress import progress
from isp_jax.design import criteria
from isp_jax.design.exchange import Candidates, exchange, greedy_start, random_start
from isp_jax.design.model import DesignModel, Envelope, design_model, parse_envelope
from isp_jax.errors import InputError
from isp_jax.information.covariance import uncertainty
from isp_jax.kinds import get_kind

__all__ = [
    "Evaluation",
    "Design",
    "design",
    "evaluate",
    "candidate_poses",
    "uniform_poses",
    "smallest_design",
]

#: candidate grid points per axis (over the envelope, then over its visible part)
CANDIDATE_STEPS = 73
#: at most this many candidates (a farthest-point subset of a denser set)
MAX_CANDIDATES = 1200
#: poses of the envelope on which G's largest predicted error is taken
EVAL_POSES = 300
#: two poses closer than this (deg) are one pose (the grid reader rejects duplicates)
DISTINCT_DEG = 1e-3
MAX_POSES = int(BOUNDS["n_poses"].high)  # the one bound of the CLI and the library
#: the default envelope of a TPOINT design: stars above the horizon (TX = cot E) and below
#: the zenith (where azimuth is undefined), degrees
TPOINT_ENVELOPE = "-180:180,15:85"
#: the spread of the moves applied to the refinement's restarts after the first (rad)
JITTER_RAD = np.deg2rad(0.5)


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
            "predicted_stderr_arcsec": _finite_or_none(self.stderr_arcsec),
            "criterion_value": _number(self.criterion_value),
            "max_predicted_error_arcsec": _number(self.max_error_arcsec),
            "observability": _finite_or_none(self.observability),
        }


def _number(x: float):
    return float(x) if np.isfinite(x) else None


def _finite_or_none(d: dict) -> dict:
    return {k: _number(v) for k, v in d.items()}


@dataclass(frozen=True)
class Design:
    """A measurement plan and what it will deliver (see :func:`design`).

    Attributes:
        dm: the model (setup, terms, noise).
        criterion: ``"D"``, ``"A"``, ``"E"`` or ``"G"``.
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
    #: the determined rule's scale of the verdict (None: the fit's default, 60 arcsec)
    require_arcsec: float | None = None
    check_first_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))
    check_second_rad: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def verdict(self) -> dict:
        """Whether the plan will determine every free term by the fit's own rule
        (:func:`isp_jax.information.identifiability.determined`, 60 arcsec): ``{"trusted",
        "reasons", "text"}``, as a fit's."""
        from isp_jax.information.identifiability import determined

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
    def prior_objective(self) -> str | None:
        """What the exchange minimised with a prior: the criterion's mean over the prior's
        draws (D, A) or the criterion of the mean information (E, G)."""
        if self.prior_value is None:
            return None
        from isp_jax.design.bayesian import NAMES

        return "mean_criterion" if self.criterion in NAMES else "criterion_of_mean_information"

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
        from isp_jax.data import Grid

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
            "predicted_stderr_arcsec": _finite_or_none(self.result.stderr_arcsec),
            "observability": _finite_or_none(self.result.observability),
            "baselines": {k: (v.to_json() if v else None) for k, v in self.baselines.items()},
            "criterion_value": _number(self.result.criterion_value),
            "max_predicted_error_arcsec": _number(self.result.max_error_arcsec),
            "exchange_criterion_value": _number(self.exchange_value),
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
            else _number(self.prior_value),
            "prior_criterion_value_check": None
            if self.prior_value_check is None
            else _number(self.prior_value_check),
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


# ------------------------------------------------------------------ envelope and baselines


def _mesh(lo, hi, steps: int):
    a, b = (np.linspace(lo[i], hi[i], steps) for i in range(2))
    first, second = np.meshgrid(a, b, indexing="xy")
    return first.ravel(), second.ravel()


def _lattice(env: Envelope, resolution_deg: float):
    axes = [
        np.arange(math.ceil(lo / resolution_deg - 1e-9), math.floor(hi / resolution_deg + 1e-9) + 1)
        * resolution_deg
        for lo, hi in (env.first_deg, env.second_deg)
    ]
    if axes[0].size * axes[1].size > 400_000:
        raise InputError(f"resolution_deg {resolution_deg:g} (the command line's "
                         f"--resolution-deg) gives too many candidate poses "
                         f"over {env.text()}: choose a coarser resolution")  # fmt: skip
    first, second = np.meshgrid(*axes, indexing="xy")
    return np.deg2rad(np.round(first.ravel(), 10)), np.deg2rad(np.round(second.ravel(), 10))


def candidate_poses(dm: DesignModel, env: Envelope, steps: int = CANDIDATE_STEPS,
                    constraints=None):  # fmt: skip
    """The candidate poses ``(first, second)`` (rad): a ``steps x steps`` grid over the
    envelope and, for a mirror, a second one over the bounding box of its visible part;
    with ``constraints`` (:mod:`isp_jax.design.robust`) the lattice of its resolution, cut
    to the poses that meet them, azimuth ``±180°`` counted once."""
    from isp_jax.design import robust

    constraints = constraints or robust.Constraints()
    lo, hi = env.lo_rad, env.hi_rad
    first, second = _mesh(lo, hi, steps)
    seen = dm.visible(first, second)
    if dm.setup.target == "mirror" and np.any(seen):
        pad = (hi - lo) / (steps - 1)
        lo2 = np.maximum(np.array([first[seen].min(), second[seen].min()]) - pad, lo)
        hi2 = np.minimum(np.array([first[seen].max(), second[seen].max()]) + pad, hi)
        first, second = _mesh(lo2, hi2, steps)
        seen = dm.visible(first, second)
    if constraints.resolution_deg is not None:
        first, second = _lattice(env, constraints.resolution_deg)
        seen = dm.visible(first, second)
    keep = np.zeros(first.shape, dtype=bool)
    keep[robust.dedupe_azimuth(first, second)] = True
    seen &= keep
    if np.any(seen):
        seen[seen] = robust.allowed(dm, constraints, first[seen], second[seen])
    if not np.any(seen):
        raise InputError(
            f"no pose of the envelope {env.text()} can be read (the autocollimator sees "
            "readouts within a few degrees, within the joints' ranges, for every error of "
            "the prior): choose a smaller envelope or prior"
        )
    first, second = first[seen], second[seen]
    if first.size > MAX_CANDIDATES:
        keep = np.sort(farthest_points(first, second, MAX_CANDIDATES))
        first, second = first[keep], second[keep]
    return first, second


def farthest_points(first, second, n: int, start: int | None = None) -> np.ndarray:
    """Indices of ``n`` points chosen by farthest-point sampling (a maximin spread)."""
    x, y = np.degrees(np.asarray(first, float)), np.degrees(np.asarray(second, float))
    k = int(np.argmin((x - x.mean()) ** 2 + (y - y.mean()) ** 2)) if start is None else start
    chosen = [k]
    gap = np.sqrt((x - x[k]) ** 2 + (y - y[k]) ** 2)
    d, e = np.empty_like(gap), np.empty_like(gap)
    for _ in range(min(n, x.size) - 1):
        k = int(np.argmax(gap))
        chosen.append(k)
        np.square(np.subtract(x, x[k], out=d), out=d)
        d += np.square(np.subtract(y, y[k], out=e), out=e)
        np.minimum(gap, np.sqrt(d, out=d), out=gap)
    return np.asarray(chosen)


def uniform_poses(cand_first, cand_second, n: int):
    """``n`` poses spread uniformly over the candidate set (farthest-point sampling)."""
    idx = farthest_points(cand_first, cand_second, n)
    return cand_first[idx], cand_second[idx]


def _eval_sens(dm: DesignModel, cand_first, cand_second) -> np.ndarray:
    """G's envelope: the unwhitened rows (arcsec per arcsec) at ``EVAL_POSES`` poses."""
    idx = farthest_points(cand_first, cand_second, EVAL_POSES)
    return dm.numpy_rows(cand_first[idx], cand_second[idx]) * dm.noise_arcsec


def _stack(rows: np.ndarray) -> np.ndarray:
    """``(n, channels, p)`` -> the whitened Jacobian ``(channels * n, p)`` (channel-major)."""
    return np.transpose(rows, (1, 0, 2)).reshape(-1, rows.shape[-1])


def evaluate(dm: DesignModel, first, second, name: str, sens, given_rows=None) -> Evaluation:
    """The :class:`Evaluation` of poses ``first, second`` (rad) plus ``given_rows``."""
    first, second = np.atleast_1d(first), np.atleast_1d(second)
    rows = dm.numpy_rows(first, second)
    if given_rows is not None and len(given_rows):
        rows = np.concatenate([given_rows, rows])
    jac = _stack(rows)
    u = uncertainty(jac, dm.names, s2=1.0)
    info = jac.T @ jac
    value = float(criteria.values(name, info, sens))
    worst = float(np.sqrt(criteria.values("G", info, sens))) if sens is not None else np.nan
    return Evaluation(
        n_poses=int(first.size),
        first_rad=np.asarray(first, dtype=np.float64),
        second_rad=np.asarray(second, dtype=np.float64),
        stderr_arcsec=dict(zip(dm.names, map(float, u.stderr_or_inf), strict=True)),
        criterion_value=value,
        max_error_arcsec=worst,
        observability=criteria.observability(jac, rows.shape[0]),
    )


def _paper_baseline(dm, env, name, sens, given_rows) -> Evaluation | None:
    from isp_jax.data import paper_poses

    first, second = paper_poses()
    lo, hi = env.lo_rad - 1e-12, env.hi_rad + 1e-12
    inside = np.all((first >= lo[0]) & (first <= hi[0]) & (second >= lo[1]) & (second <= hi[1]))
    if not (inside and np.all(dm.visible(first, second))):
        return None
    rows = dm.numpy_rows(first, second)
    if not np.all(np.isfinite(rows)):
        return None
    return evaluate(dm, first, second, name, sens, given_rows)


# ------------------------------------------------------------------ the search


def _feasible(dm: DesignModel, x: np.ndarray, given: np.ndarray, min_spacing: float) -> bool:
    if not np.all(dm.visible(x[:, 0], x[:, 1])):
        return False
    pts = np.degrees(np.concatenate([given, x]))
    d = pts[:, None, :] - pts[None, :, :]
    d[..., 0] = (d[..., 0] + 180.0) % 360.0 - 180.0
    dist = np.sqrt(np.sum(d**2, axis=-1))[len(given) :, :]
    np.fill_diagonal(dist[:, len(given) :], np.inf)
    return bool(dist.min(initial=np.inf) >= max(min_spacing, DISTINCT_DEG))


def _exchanged(cand, n, name, sens, min_spacing, restarts, rng, bar):
    designs = []
    for r in range(restarts):
        start = greedy_start(cand, n, name, sens, min_spacing, rng) if r == 0 else None
        if start is None:
            start = random_start(cand, n, min_spacing, rng)
            if not np.isfinite(
                criteria.values(name, cand.given_info + cand.info[start].sum(0), sens)
            ):
                start = greedy_start(cand, n, name, sens, min_spacing, rng)
        if len(start) < n:
            raise InputError(
                f"only {len(start)} candidate poses are at least the minimum spacing apart; "
                f"lower --min-spacing or --n-poses ({n})"
            )
        designs.append(exchange(cand, start, name, sens, min_spacing=min_spacing))
        bar.update()
    return designs


def _search(dm, cand, env, n, name, sens, min_spacing, restarts, rng, refine_steps, given):
    """The best design of ``n`` poses: ``(x (n, 2), exchange value, refined, history)``."""
    from isp_jax.design.refine import refine

    stages = restarts + (refine_steps > 0)
    bar = progress(total=stages, desc=f"design of {n} poses", unit="stage")
    designs = _exchanged(cand, n, name, sens, min_spacing, restarts, rng, bar)
    best_i = int(np.argmin([v for _, v, _ in designs]))
    idx, ex_value, history = designs[best_i]
    best_x = np.stack([cand.first[idx], cand.second[idx]], axis=1)
    best_value, refined = ex_value, False
    if refine_steps > 0:
        starts = np.stack([np.stack([cand.first[d], cand.second[d]], 1) for d, _, _ in designs])
        # restarts that exchanged to the same design start from a slightly moved copy
        jitter = rng.normal(0.0, JITTER_RAD, starts.shape)
        jitter[0] = 0.0
        starts = starts + jitter
        lo, hi = env.lo_rad, env.hi_rad
        for x in refine(
            dm,
            name,
            starts,
            cand.given_info,
            given,
            sens,
            lo,
            hi,
            # distinct poses at least: an optimal plan pulls poses onto the same point,
            # which the exact check below refuses (it kept no refinement at spacing 0)
            min_spacing=max(min_spacing, 10 * DISTINCT_DEG),
            steps=refine_steps,
        ):
            rows = dm.numpy_rows(x[:, 0], x[:, 1])
            info = cand.given_info + np.einsum("kcp,kcq->pq", rows, rows)
            value = float(criteria.values(name, info, sens))
            if value < best_value and _feasible(dm, x, given, min_spacing):
                best_x, best_value, refined = x, value, True
        bar.update()  # the refinement: one compiled program over every start
    bar.close()
    return best_x, ex_value, refined, history


def _prepare(setup, model, free, noise_arcsec, envelope, given, constraints=None):
    setup = get_kind(model).design_setup(setup)
    if envelope is None and get_kind(model).tpoint_names:
        envelope = TPOINT_ENVELOPE  # stars: the joint's -90..90 holds the horizon (TX infinite)
    env = envelope if isinstance(envelope, Envelope) else parse_envelope(envelope, setup)
    probe = design_model(setup, model, free, noise_arcsec, *_mesh(env.lo_rad, env.hi_rad, 9))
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
    g_first, g_second, g_rows = _given(dm, given)
    cand = Candidates(
        cand_f,
        cand_s,
        dm.numpy_rows(cand_f, cand_s),
        given_first=g_first,
        given_second=g_second,
        given_rows=g_rows,
    )
    if constraints is not None and constraints.prior is not None:
        _with_prior_draws(cand, dm, constraints.prior, (g_first, g_second), given)
    return dm, env, cand, (g_first, g_second, g_rows), constraints


def _with_prior_draws(cand: Candidates, dm: DesignModel, prior, given_poses, given) -> None:
    """Set the candidates' (and given poses') rows at the prior's draws, and their mean
    information for the starts (the Bayesian criterion, :mod:`isp_jax.design.bayesian`)."""
    from isp_jax.design.bayesian import information
    from isp_jax.design.robust import prior_rows

    thetas = prior.draw_set()
    draws = prior_rows(dm, thetas, cand.first, cand.second)
    cand.draw_rows, cand.draw_info = draws, information(draws)
    cand.info = np.einsum("skcp,skcq->kpq", draws, draws) / draws.shape[0]
    cand.given_draws = _given_draws(dm, thetas, given_poses, given)
    cand.given_info = cand.given_draws.mean(axis=0)


def _given_draws(dm: DesignModel, thetas, given_poses, given) -> np.ndarray:
    """The given poses' information at each truth ``thetas``: ``(S, p, p)``."""
    p = len(dm.names)
    first, second = given_poses
    if not np.size(first):
        return np.zeros((len(thetas), p, p))
    from isp_jax.design.robust import prior_rows

    rows = prior_rows(dm, thetas, first, second) * _given_mask(dm, given)[None, ..., None]
    return np.einsum("skcp,skcq->spq", rows, rows)


def _given_mask(dm: DesignModel, given) -> np.ndarray:
    """``(n, channels)``: the measured readouts of ``given``'s used poses."""
    from isp_jax.data import Grid

    if given is None:
        return np.ones((0, len(dm.channels)), dtype=bool)
    if isinstance(given, Grid):
        mask = np.stack([given.mask(c) for c in dm.channels], axis=1)
    else:
        mask = np.repeat(~given.masked[:, None], len(dm.channels), axis=1)
    return mask[mask.any(axis=1)]


def _given(dm: DesignModel, given):
    """``(first, second, rows)`` of the measured poses of ``given`` (a grid or run, or None)."""
    if given is None:
        return np.zeros(0), np.zeros(0), None
    from isp_jax.data import Grid

    if isinstance(given, Grid):
        first, second = (given.command(c) for c in dm.setup.envelope)
        mask = np.stack([given.mask(c) for c in dm.channels], axis=1)
    else:
        first, second = given.obs_az, given.obs_el
        mask = np.repeat(~given.masked[:, None], len(dm.channels), axis=1)
    used = mask.any(axis=1)
    first, second = first[used], second[used]
    rows = dm.numpy_rows(first, second) * _given_mask(dm, given)[..., None] if first.size else None
    return first, second, rows


def design(
    *,
    setup="paper",
    model: str = "kinematic",
    free=None,
    n_poses: int = 21,
    envelope: str | Envelope | None = None,
    noise_arcsec: float = 1.0,
    criterion: str = "D",
    min_spacing_deg: float = 0.0,
    given=None,
    restarts: int = 6,
    seed: int = 0,
    refine_steps: int | None = None,
    constraints=None,
    check_poses: int = 0,
    _prepared=None,
) -> Design:
    """The measurement plan of ``n_poses`` poses for ``model`` on ``setup`` (module docstring).

    Args:
        setup: a setup name, TOML file or ``Setup`` (``altaz`` for ``model="tpoint"``).
        model: ``"kinematic"``, ``"paper"`` or ``"tpoint"``.
        free: the terms to identify (default: the model's default free set).
        n_poses: poses to plan (new ones, when ``given``).
        envelope: ``"AZ0:AZ1,EL0:EL1"`` in degrees of the two envelope commands
            (default: the joints' ranges, the azimuth-like one within ±180°; TPOINT:
            :data:`TPOINT_ENVELOPE`).
        noise_arcsec: the readout noise σ of each channel (arcsec).
        criterion: ``"D"``, ``"A"``, ``"E"`` or ``"G"`` (:data:`~isp_jax.design.criteria.CRITERIA`).
        min_spacing_deg: the least distance between two poses (degrees).
        given: a measured :class:`~isp_jax.data.Grid` or ``PointingRun`` to augment.
        restarts: exchange starts (one greedy, the others random), all refined at once.
        seed: the seed of the random starts.
        refine_steps: Adam steps of the refinement (0: exchange only; always 0 with
            active ``constraints``, whose lattice and prior the refinement does not know).
        constraints: a :class:`isp_jax.design.robust.Constraints`, or a function of the
            free terms' names returning one (a prior needs them).
        check_poses: poses added beyond ``n_poses`` for the lack-of-fit test
            (:mod:`isp_jax.fitting.lack_of_fit`): an optimal plan puts its poses where the
            model is most sensitive, often on a few clusters, and leaves no freedom to test
            whether the model is adequate; the check poses are the candidates farthest from
            every planned (and given) pose, one after another (maximin, degrees).
        _prepared: the model, envelope and candidates of an earlier call with the same
            setup, model, free, noise, envelope and given (:func:`smallest_design`).
    """
    from isp_jax.design.refine import REFINE_STEPS

    name = criteria.check_criterion(criterion)
    n = _check_count(n_poses, "n_poses")
    restarts = _check_count(restarts, "restarts")
    spacing = _check_spacing(min_spacing_deg)
    prepared = _prepared or _prepare(setup, model, free, noise_arcsec, envelope, given,
                                     constraints)  # fmt: skip
    dm, env, cand, (g_first, g_second, g_rows), constraints = prepared
    _check_enough(dm, n, g_rows, len(cand))
    _check_separable(prepared)
    sens = _eval_sens(dm, cand.first, cand.second)
    rng = np.random.default_rng(seed)
    steps = REFINE_STEPS if refine_steps is None else int(refine_steps)
    if constraints is not None and constraints.active:
        steps = 0
    given_pts = np.stack([g_first, g_second], axis=1)
    x, ex_value, refined, history = _search(
        dm, cand, env, n, name, sens, spacing, restarts, rng, steps, given_pts
    )
    check = _check_poses(cand, np.concatenate([given_pts, x]), _check_number(check_poses))
    d = _finish(dm, env, cand, name, sens, np.concatenate([x, check]), ex_value, refined,
                spacing, g_first, g_second, g_rows, history)  # fmt: skip
    d = replace(d, check_first_rad=check[:, 0], check_second_rad=check[:, 1])
    return _with_constraints(_separated(d, g_rows), constraints, cand, name, sens, given)


def _check_number(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise InputError(f"check_poses={value!r} must be an integer >= 0")
    return int(value)


def _check_poses(cand: Candidates, taken: np.ndarray, k: int) -> np.ndarray:
    """``k`` candidates (rad, ``(k, 2)``), each the farthest (degrees) from every pose taken
    so far: the planned ones, the given ones and the check poses already chosen."""
    if k == 0:
        return np.zeros((0, 2))
    points = np.degrees(np.stack([cand.first, cand.second], axis=1))
    taken = np.degrees(np.asarray(taken, dtype=np.float64).reshape(-1, 2))
    nearest = np.full(len(points), np.inf)
    for pose in taken:
        nearest = np.minimum(nearest, np.hypot(*(points - pose).T))
    chosen = []
    for _ in range(min(k, len(points))):
        i = int(np.argmax(nearest))
        if not nearest[i] > 0:
            break  # every candidate is taken
        chosen.append(i)
        nearest = np.minimum(nearest, np.hypot(*(points - points[i]).T))
    if len(chosen) < k:
        raise InputError(f"{k} check poses asked but only {len(chosen)} candidates are left")
    return np.stack([cand.first[chosen], cand.second[chosen]], axis=1)


def _not_separable(jac, names) -> str | None:
    """The combinations the whitened rows ``jac`` cannot separate, as text, or None."""
    from isp_jax.information.identifiability import analyse

    ident = analyse(jac, names)
    if ident.identifiable:
        return None
    return "; ".join(c.text() for c in ident.combinations) + f" ({ident.suggestion})"


def _check_separable(prepared) -> None:
    """InputError when no poses of the envelope separate the free terms: all candidates
    (and the given poses) together cannot, so no design of them can."""
    dm, env, cand, (_, _, g_rows) = prepared[:4]
    rows = cand.rows if g_rows is None else np.concatenate([g_rows, cand.rows])
    said = _not_separable(_stack(rows), dm.names)
    if said is not None:
        raise InputError(f"no poses of the envelope {env.text()} separate the free terms: {said}")


def _separated(d: Design, g_rows) -> Design:
    """``d``, or InputError when its poses leave a combination of the free terms unseparated
    (infinite predicted standard errors): too few poses for these terms."""
    if all(np.isfinite(list(d.result.stderr_arcsec.values()))):
        return d
    rows = d.dm.numpy_rows(d.result.first_rad, d.result.second_rad)
    rows = rows if g_rows is None else np.concatenate([g_rows, rows])
    said = _not_separable(_stack(rows), d.dm.names) or "predicted standard errors are infinite"
    raise InputError(f"{d.result.n_poses} poses cannot separate the free terms: {said}; plan more")


def _with_constraints(d: Design, constraints, cand, name, sens, given=None) -> Design:
    if constraints is None:
        return d
    value = check = None
    if constraints.prior is not None:
        from isp_jax.design.robust import N_CHECK_DRAWS, prior_criterion, prior_rows

        rows = cand.draw_rows[:, _indices(cand, d.first_rad, d.second_rad)]
        value = prior_criterion(name, rows, cand.given_draws, sens)
        thetas = constraints.prior.draws(N_CHECK_DRAWS, seed=1)
        rows = prior_rows(d.dm, thetas, d.first_rad, d.second_rad)
        poses = (d.given_first_rad, d.given_second_rad)
        check = prior_criterion(name, rows, _given_draws(d.dm, thetas, poses, given), sens)
    return replace(d, constraints=constraints, prior_value=value, prior_value_check=check)


def _indices(cand: Candidates, first, second) -> np.ndarray:
    """The candidate index of each pose (the design's poses are candidates)."""
    gap = np.abs(cand.first[None, :] - np.asarray(first)[:, None])
    gap += np.abs(cand.second[None, :] - np.asarray(second)[:, None])
    return np.argmin(gap, axis=1)


def _finish(
    dm,
    env,
    cand,
    name,
    sens,
    x,
    ex_value,
    refined,
    spacing,
    g_first,
    g_second,
    g_rows,
    history,
    target=None,
) -> Design:
    result = evaluate(dm, x[:, 0], x[:, 1], name, sens, g_rows)
    uf, us = uniform_poses(cand.first, cand.second, result.n_poses)
    baselines = {
        "paper_grid": _paper_baseline(dm, env, name, sens, g_rows),
        "uniform": evaluate(dm, uf, us, name, sens, g_rows),
    }
    return Design(
        dm,
        name,
        env,
        result,
        baselines,
        ex_value,
        refined,
        spacing,
        g_first,
        g_second,
        len(cand),
        target,
        history,
    )


def _check_count(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{what}={value!r} must be a positive integer")
    if value > MAX_POSES:
        raise InputError(f"{what}={value!r} exceeds {MAX_POSES}")
    return int(value)


def _check_spacing(value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"min_spacing_deg={value!r} is not a number (degrees)") from None
    if not (np.isfinite(value) and value >= 0):
        raise InputError(f"min_spacing_deg={value!r} must be finite and >= 0 (degrees)")
    return value


def _check_enough(dm: DesignModel, n: int, given_rows, n_cand: int) -> None:
    n_given = 0 if given_rows is None else len(given_rows)
    if (n + n_given) * len(dm.channels) < len(dm.names):
        raise InputError(
            f"{n} poses give {n * len(dm.channels)} readouts for {len(dm.names)} free terms "
            f"({', '.join(dm.names)}): plan more poses or free fewer terms"
        )
    if n > n_cand:
        raise InputError(f"{n} poses asked but the envelope holds {n_cand} candidates")


def _probe_worst(prepared, n, name, spacing, seed) -> float:
    """The largest predicted standard error of an exchange-only design of ``n`` poses,
    from the candidates' rows (no new compile); ``inf`` when ``n`` poses cannot do."""
    dm, _, cand, (_, _, g_rows), _ = prepared
    try:
        _check_enough(dm, n, g_rows, len(cand))
        sens = _eval_sens(dm, cand.first, cand.second) if name == "G" else None
        rng = np.random.default_rng(seed)
        with progress(total=2, desc=f"design: trying {n} poses", unit="start") as bar:
            designs = _exchanged(cand, n, name, sens, spacing, 2, rng, bar)
    except InputError:
        return np.inf
    idx = designs[int(np.argmin([v for _, v, _ in designs]))][0]
    rows = cand.rows[idx] if g_rows is None else np.concatenate([g_rows, cand.rows[idx]])
    return float(np.max(uncertainty(_stack(rows), dm.names, s2=1.0).stderr_or_inf))


def smallest_design(target_arcsec: float, *, max_poses: int = 200, **kwargs) -> Design:
    """The design with the fewest poses whose every predicted standard error is at most
    ``target_arcsec``: doubling then bisection on ``N`` with exchange-only designs, then
    the full :func:`design` at that ``N`` (one more pose while it misses the target)."""
    target = float(target_arcsec)
    if not (np.isfinite(target) and target > 0):
        raise InputError(f"target_arcsec={target_arcsec!r} must be a positive number")
    kwargs.pop("n_poses", None)
    keys = ("setup", "model", "free", "noise_arcsec", "envelope", "given", "constraints")
    defaults = {"setup": "paper", "model": "kinematic", "free": None, "noise_arcsec": 1.0,
                "envelope": None, "given": None, "constraints": None}  # fmt: skip
    prepared = _prepare(*(kwargs.get(k, defaults[k]) for k in keys))
    _check_separable(prepared)
    name = criteria.check_criterion(kwargs.get("criterion", "D"))
    spacing = _check_spacing(kwargs.get("min_spacing_deg", 0.0))
    seed = kwargs.get("seed", 0)
    lo, hi = 0, 1
    while (w := _probe_worst(prepared, hi, name, spacing, seed)) > target and hi < max_poses:
        lo, hi = hi, min(2 * hi, max_poses)
    if w > target:
        raise InputError(
            f"no design of up to {max_poses} poses reaches {target:g} arcsec on every term"
        )
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok = _probe_worst(prepared, mid, name, spacing, seed) <= target
        lo, hi = (lo, mid) if ok else (mid, hi)
    for n in range(hi, max_poses + 1):
        d = design(n_poses=n, _prepared=prepared, **kwargs)
        if max(d.result.stderr_arcsec.values()) <= target:
            return _with_target(d, target)
    raise InputError(f"no design of up to {max_poses} poses reaches {target:g} arcsec")


def _with_target(d: Design, target: float) -> Design:
    return replace(d, target_arcsec=target)
