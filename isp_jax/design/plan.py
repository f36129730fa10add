"""``design(...) -> Design``: the measurement plan that identifies an error model best.

Steps (each module says how):

1. the setting (:mod:`isp_jax.design.setting`): the envelope
   (:mod:`isp_jax.design.model`), a box of the setup's two envelope commands, cut to
   the poses an autocollimator can read (a mirror target); a fine candidate grid over
   it (:mod:`isp_jax.design.candidates`);
2. the search (:mod:`isp_jax.design.search`): exchange (:mod:`isp_jax.design.exchange`)
   from ``restarts`` starts (one greedy, the rest random), for a criterion of
   :data:`~isp_jax.design.criteria.CRITERIA`; continuous refinement of all the
   exchanged designs at once (:mod:`isp_jax.design.refine`); a refined design is kept
   only when it is feasible and its exact criterion is better than its start's;
3. the predicted standard errors of the result, and of two baselines in the same
   envelope (:mod:`isp_jax.design.evaluation`), by the one rule
   :func:`isp_jax.information.covariance.uncertainty` with ``s² = 1`` and σ the readout
   noise: the paper's 63 poses (``paper_grid``, when they lie in the envelope) and
   ``N`` poses spread uniformly over it (``uniform``: farthest-point sampling of the
   candidates, a maximin design); the :class:`Design` (:mod:`isp_jax.design.result`).

``given`` poses (already measured) enter every information matrix;
``target_arcsec`` searches the smallest ``N`` whose every standard error is at
most the target (:func:`smallest_design`). ``constraints``
(:class:`isp_jax.design.robust.Constraints`: a prior on the errors, a resolution,
excluded boxes; every joint's range always) cut the candidates to the poses that stay
measurable, average the criterion over the prior's draws (a criterion
``averaged_over_prior``, D and A; E and G: the mean information,
:mod:`isp_jax.design.bayesian`), and leave out the refinement.
"""

from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np

from isp_jax._arguments import BOUNDS
from isp_jax._progress import progress
from isp_jax.design.candidates import candidate_poses, choose_check_poses, uniform_poses
from isp_jax.design.criteria import Criterion, get_criterion
from isp_jax.design.evaluation import baselines, envelope_sensitivities, evaluate, stack_rows
from isp_jax.design.model import Envelope
from isp_jax.design.refine import REFINE_STEPS
from isp_jax.design.result import Design, Evaluation
from isp_jax.design.robust import N_CHECK_DRAWS, prior_criterion, prior_rows
from isp_jax.design.search import Searched, exchanged, search
from isp_jax.design.setting import Setting, prepare
from isp_jax.errors import InputError
from isp_jax.information.covariance import uncertainty
from isp_jax.information.identifiability import analyse

__all__ = [
    "Evaluation",
    "Design",
    "design",
    "evaluate",
    "candidate_poses",
    "uniform_poses",
    "smallest_design",
]

MAX_POSES = int(BOUNDS["n_poses"].high)  # the one bound of the CLI and the library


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
    _prepared: Setting | None = None,
) -> Design:
    """The measurement plan of ``n_poses`` poses for ``model`` on ``setup`` (module docstring).

    Args:
        setup: a setup name, TOML file or ``Setup`` (``altaz`` for ``model="tpoint"``).
        model: ``"kinematic"``, ``"paper"`` or ``"tpoint"``.
        free: the terms to identify (default: the model's default free set).
        n_poses: poses to plan (new ones, when ``given``).
        envelope: ``"AZ0:AZ1,EL0:EL1"`` in degrees of the two envelope commands
            (default: the joints' ranges, the azimuth-like one within ±180°; TPOINT:
            :data:`~isp_jax.design.setting.TPOINT_ENVELOPE`).
        noise_arcsec: the readout noise σ of each channel (arcsec).
        criterion: a name of :data:`~isp_jax.design.criteria.CRITERIA` (``"D"``, ``"A"``,
            ``"E"``, ``"G"``, case-insensitive) or a registered criterion.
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
        _prepared: the :class:`~isp_jax.design.setting.Setting` of an earlier call with the
            same setup, model, free, noise, envelope, given and constraints
            (:func:`smallest_design`).
    """
    crit = get_criterion(criterion)
    n = _check_count(n_poses, "n_poses")
    restarts = _check_count(restarts, "restarts")
    spacing = _check_spacing(min_spacing_deg)
    setting = _prepared or prepare(setup, model, free, noise_arcsec, envelope, given,
                                   constraints)  # fmt: skip
    _check_enough(setting, n)
    _check_separable(setting)
    sens = envelope_sensitivities(setting.dm, setting.candidates)
    steps = REFINE_STEPS if refine_steps is None else int(refine_steps)
    if setting.constraints is not None and setting.constraints.active:
        steps = 0
    found = search(setting, n, crit, sens, min_spacing=spacing, restarts=restarts,
                   rng=np.random.default_rng(seed), refine_steps=steps)  # fmt: skip
    taken = np.concatenate([setting.given.poses, found.poses])
    check = choose_check_poses(setting.candidates, taken, _check_number(check_poses))
    plan = _plan(setting, crit, sens, found, check, spacing)
    return _with_constraints(_separated(plan, setting), setting, crit, sens)


def _plan(setting: Setting, crit: Criterion, sens, found: Searched, check: np.ndarray,
          spacing: float) -> Design:  # fmt: skip
    """The :class:`Design` of the poses found and the check poses, with its baselines."""
    dm, given = setting.dm, setting.given
    x = np.concatenate([found.poses, check])
    result = evaluate(dm, x[:, 0], x[:, 1], crit, sens, given.rows)
    return Design(
        dm=dm,
        criterion=crit.name,
        envelope=setting.envelope,
        result=result,
        baselines=baselines(
            dm, setting.envelope, setting.candidates, result.n_poses, crit, sens, given.rows
        ),
        exchange_value=found.exchange_value,
        refined=found.refined,
        min_spacing_deg=spacing,
        given_first_rad=given.first,
        given_second_rad=given.second,
        n_candidates=len(setting.candidates),
        history=found.history,
        check_first_rad=check[:, 0],
        check_second_rad=check[:, 1],
    )


def _check_number(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise InputError(f"check_poses={value!r} must be an integer >= 0")
    return int(value)


def _not_separable(jac, names) -> str | None:
    """The combinations the whitened rows ``jac`` cannot separate, as text, or None."""
    ident = analyse(jac, names)
    if ident.identifiable:
        return None
    return "; ".join(c.text() for c in ident.combinations) + f" ({ident.suggestion})"


def _with_given(rows: np.ndarray, setting: Setting) -> np.ndarray:
    """The given poses' rows, then ``rows``: the whitened Jacobian of a plan."""
    g_rows = setting.given.rows
    return stack_rows(rows if g_rows is None else np.concatenate([g_rows, rows]))


def _check_separable(setting: Setting) -> None:
    """InputError when no poses of the envelope separate the free terms: all candidates
    (and the given poses) together cannot, so no design of them can."""
    said = _not_separable(_with_given(setting.candidates.rows, setting), setting.dm.names)
    if said is not None:
        raise InputError(f"no poses of the envelope {setting.envelope.text()} separate the "
                         f"free terms: {said}")  # fmt: skip


def _separated(d: Design, setting: Setting) -> Design:
    """``d``, or InputError when its poses leave a combination of the free terms unseparated
    (infinite predicted standard errors): too few poses for these terms."""
    if all(np.isfinite(list(d.result.stderr_arcsec.values()))):
        return d
    rows = d.dm.numpy_rows(d.result.first_rad, d.result.second_rad)
    said = (_not_separable(_with_given(rows, setting), d.dm.names)
            or "predicted standard errors are infinite")  # fmt: skip
    raise InputError(f"{d.result.n_poses} poses cannot separate the free terms: {said}; plan more")


def _with_constraints(d: Design, setting: Setting, crit: Criterion, sens) -> Design:
    """``d`` with its constraints and, with a prior, the criterion averaged over the prior's
    draws (those the exchange used, and :data:`~isp_jax.design.robust.N_CHECK_DRAWS`
    independent ones)."""
    constraints = setting.constraints
    if constraints is None:
        return d
    if constraints.prior is None:
        return replace(d, constraints=constraints)
    cand = setting.candidates
    rows = cand.draws.rows[:, cand.indices(d.first_rad, d.second_rad)]
    value = prior_criterion(crit, rows, cand.draws.given, sens)
    thetas = constraints.prior.draws(N_CHECK_DRAWS, seed=1)
    rows = prior_rows(d.dm, thetas, d.first_rad, d.second_rad)
    check = prior_criterion(crit, rows, setting.given.information_at(d.dm, thetas), sens)
    objective = ("mean_criterion" if crit.averaged_over_prior
                 else "criterion_of_mean_information")  # fmt: skip
    return replace(d, constraints=constraints, prior_value=value, prior_value_check=check,
                   prior_objective=objective)  # fmt: skip


def _check_count(value, what: str) -> int:
    """A positive integer within its bound of the one table (``BOUNDS[what]``)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{what}={value!r} must be a positive integer")
    high = int(BOUNDS[what].high)
    if value > high:
        raise InputError(f"{what}={value!r} exceeds {high}")
    return int(value)


def _check_spacing(value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"min_spacing_deg={value!r} is not a number (degrees)") from None
    if not (np.isfinite(value) and value >= 0):
        raise InputError(f"min_spacing_deg={value!r} must be finite and >= 0 (degrees)")
    return value


def _check_enough(setting: Setting, n: int) -> None:
    dm, g_rows = setting.dm, setting.given.rows
    n_given = 0 if g_rows is None else len(g_rows)
    if (n + n_given) * len(dm.channels) < len(dm.names):
        raise InputError(
            f"{n} poses give {n * len(dm.channels)} readouts for {len(dm.names)} free terms "
            f"({', '.join(dm.names)}): plan more poses or free fewer terms"
        )
    if n > len(setting.candidates):
        raise InputError(
            f"{n} poses asked but the envelope holds {len(setting.candidates)} candidates"
        )


def _probe_worst(setting: Setting, n: int, crit: Criterion, spacing: float, seed) -> float:
    """The largest predicted standard error of an exchange-only design of ``n`` poses,
    from the candidates' rows (no new compile); ``inf`` when ``n`` poses cannot do."""
    cand = setting.candidates
    try:
        _check_enough(setting, n)
        sens = envelope_sensitivities(setting.dm, cand) if crit.needs_envelope else None
        rng = np.random.default_rng(seed)
        with progress(total=2, desc=f"design: trying {n} poses", unit="start") as bar:
            designs = exchanged(cand, n, crit, sens, spacing, 2, rng, bar)
    except InputError:
        return np.inf
    best = designs[int(np.argmin([d.value for d in designs]))]
    jac = _with_given(cand.rows[best.design], setting)
    return float(np.max(uncertainty(jac, setting.dm.names, s2=1.0).stderr_or_inf))


def smallest_design(target_arcsec: float, *, max_poses: int = 200, **kwargs) -> Design:
    """The design with the fewest poses whose every predicted standard error is at most
    ``target_arcsec``: doubling then bisection on ``N`` with exchange-only designs, then
    the full :func:`design` at that ``N`` (one more pose while it misses the target).

    ``kwargs`` are :func:`design`'s (``n_poses`` aside), with its defaults.
    """
    target = float(target_arcsec)
    if not (np.isfinite(target) and target > 0):
        raise InputError(f"target_arcsec={target_arcsec!r} must be a positive number")
    kwargs.pop("n_poses", None)
    options = inspect.signature(design).bind(**kwargs)  # design's defaults, stated once
    options.apply_defaults()
    o = options.arguments
    setting = prepare(o["setup"], o["model"], o["free"], o["noise_arcsec"], o["envelope"],
                      o["given"], o["constraints"])  # fmt: skip
    _check_separable(setting)
    crit = get_criterion(o["criterion"])
    spacing = _check_spacing(o["min_spacing_deg"])
    seed = o["seed"]
    lo, hi = 0, 1
    while (w := _probe_worst(setting, hi, crit, spacing, seed)) > target and hi < max_poses:
        lo, hi = hi, min(2 * hi, max_poses)
    if w > target:
        raise InputError(
            f"no design of up to {max_poses} poses reaches {target:g} arcsec on every term"
        )
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok = _probe_worst(setting, mid, crit, spacing, seed) <= target
        lo, hi = (lo, mid) if ok else (mid, hi)
    for n in range(hi, max_poses + 1):
        d = design(n_poses=n, _prepared=setting, **kwargs)
        if max(d.result.stderr_arcsec.values()) <= target:
            return replace(d, target_arcsec=target)
    raise InputError(f"no design of up to {max_poses} poses reaches {target:g} arcsec")
