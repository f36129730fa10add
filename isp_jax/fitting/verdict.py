"""The plausibility verdict of a fit: can its result be trusted, and if not, why.

``fit.json`` carries ``"verdict": {"trusted": bool, "reasons": [...]}``; the CLI
prints it and exits 3 when it is false, and the report opens with it. The
result is not trusted, with a reason a user can act on, when:

- the fit did not converge;
- the free set is not identifiable (the rank rule,
  :mod:`isp_jax.information.identifiability`);
- a term is not determined: its standard error exceeds the scale of
  :func:`isp_jax.information.identifiability.determined` (``--require-arcsec`` or
  60 arcsec), which the reason states;
- a fitted term leaves the small-angle domain the error model is meant for,
  ``|term| > SMALL_ANGLE_LIMIT_ARCSEC`` = 3600 arcsec (1°): error terms are
  misalignments of arcseconds to arcminutes; a degree-size one means a wrong
  setup, swapped columns or wrong units;
- a fitted term of a mirror setup (a platform read by an autocollimator) is
  implausibly large, ``PLAUSIBLE_LIMIT_ARCSEC`` = 1800 arcsec (0.5°) < ``|term|``
  <= 1°: three widths of the default prior of a term, twice the largest term of the
  example imitating the paper's Table 2. A constant offset of a readout or command
  column (a zero not set) is absorbed exactly by a zero term (``ac_zero_az`` takes
  the readout's, and the turntable's, held at 0 as the reference, too) and looked
  plausible up to 1°;
- the model explains little: the residual RMS after the fit is above
  ``EXPLAINS_LITTLE`` = 0.8 of the RMS of the readouts minus the nominal model
  (all error terms 0), while that RMS is itself above the determined scale
  (readouts already within it are an ideal platform, not a failure);
- the residual scatter is far above a stated ``--sigma-arcsec``:
  ``sqrt(χ²/dof) > SIGMA_FACTOR`` = 2;
- a term the grid cannot separate was dropped from the default free set (held
  at 0, :func:`isp_jax.build.default_free_choice`) and can bias a kept one: at
  ``DROPPED_TERM_SCALE_ARCSEC`` = 600 arcsec (the standard deviation of the
  default prior of a term, :data:`isp_jax.bayes.priors.DEFAULT_TERM_PRIOR`), the
  part of it a kept term absorbs, ``|a_k|·600``
  (:class:`isp_jax.information.identifiability.DroppedTerm`), exceeds that term's
  standard error. Dropped terms that cannot bias are listed (``notes``) without
  changing the verdict;
- two free terms are correlated ``|ρ| >= CORRELATION_LIMIT`` = 0.9999: the grid
  determines little more than their combination, and an unmodelled effect moves
  each term ``1/sqrt(1-ρ²)`` (70 and more) times as far as it moves the combination.
  (The paper's own 63-pose grid has ``|ρ|`` = 0.9998 between ``ac_zero_el`` and
  ``platform_el_zero`` and recovers both within their standard errors.)
- a grid with repeated readings fails the lack-of-fit test
  (:mod:`isp_jax.fitting.lack_of_fit`: the residuals scatter more than repeated readings
  of one pose, ``p <`` :data:`~isp_jax.fitting.lack_of_fit.ALPHA`); when it passes, the
  test's line is a note.

- readings repeat each other's poses (:func:`replication`): rows whose commands
  (a grid) or whose observed and raw positions (a pointing run) agree within
  ``REPLICA_TOL_ARCSEC`` = 1 arcsec are one pose read again (one row per reading, a
  star listed twice). The standard errors assume independent readings; readings of one
  pose that share its error (the pose's own misplacement, the star's catalogue
  position) make them too small by up to ``sqrt(n / n_distinct)``. Above
  ``REPLICA_FACTOR`` = 1.1 the result is not trusted; a few repeats are a note.

A fit with no degrees of freedom left (as many free terms as residuals) is not trusted
and said to be *exactly determined*, not unidentifiable. A refresh (``fit --from MODEL``)
is checked against the carried model's noise (:func:`refresh_check`): a scatter beyond
it is a reason; the check's numbers, a small dof and a sky coverage warning are notes.

Units hint: when the readouts' RMS is about 1/3600 (or 1/206265) of what the
nominal model predicts (e.g. eq. 34's η), the reason says the readout columns
likely hold degrees (radians) instead of arcsec; degree-size terms get a
hint about swapped columns. An ideal platform, whose terms are consistent
with zero to a few arcsec, is trusted: zero is a determined value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.fitting.lack_of_fit import ALPHA, lack_of_fit
from isp_jax.information.identifiability import Determination, determined
from isp_jax.units import ARCSEC_PER_DEG, ARCSEC_PER_RAD

__all__ = [
    "Verdict",
    "plausibility",
    "refresh_check",
    "REFRESH_ALPHA",
    "SMALL_DOF",
    "SMALL_ANGLE_LIMIT_ARCSEC",
    "EXPLAINS_LITTLE",
    "SIGMA_FACTOR",
    "DROPPED_TERM_SCALE_ARCSEC",
    "CORRELATION_LIMIT",
    "PLAUSIBLE_LIMIT_ARCSEC",
    "REPLICA_TOL_ARCSEC",
    "REPLICA_FACTOR",
    "Replication",
    "replication",
]

SMALL_ANGLE_LIMIT_ARCSEC = 3600.0
EXPLAINS_LITTLE = 0.8
SIGMA_FACTOR = 2.0
#: the size of a dropped term the verdict guards against (arcsec): DEFAULT_TERM_PRIOR's sd,
#: written out so that the verdict does not import the sampler (tested equal)
DROPPED_TERM_SCALE_ARCSEC = 600.0
CORRELATION_LIMIT = 0.9999
PLAUSIBLE_LIMIT_ARCSEC = 3 * DROPPED_TERM_SCALE_ARCSEC
#: two readings whose poses agree within this (arcsec, every coordinate) read one pose
REPLICA_TOL_ARCSEC = 1.0
#: standard errors possibly too small by more than this factor are not trusted
REPLICA_FACTOR = 1.1


@dataclass(frozen=True)
class Replication:
    """Readings that repeat a pose: ``n_readings`` used rows, ``n_distinct`` poses among
    them; ``factor = sqrt(n_readings / n_distinct)``, how much too small the standard
    errors can be when the readings of one pose share its error."""

    n_readings: int
    n_distinct: int

    @property
    def n_repeats(self) -> int:
        return self.n_readings - self.n_distinct

    @property
    def factor(self) -> float:
        return float(np.sqrt(self.n_readings / max(self.n_distinct, 1)))

    def text(self) -> str:
        return (
            f"{self.n_repeats} of {self.n_readings} readings repeat another reading's pose "
            f"(within {REPLICA_TOL_ARCSEC:g} arcsec; {self.n_distinct} distinct poses): the "
            f"standard errors assume {self.n_readings} independent readings, and readings of "
            "one pose that share its error make them too small by up to "
            f"{self.factor:.2f}x. Average the readings of each pose (one row per pose) or "
            "drop the repeats"
        )


def _pose_coordinates(problem) -> np.ndarray | None:
    """The used readings' poses, ``(n, k)`` arcsec (a pointing run's azimuths scaled by
    cos E, so that a distance is on the sky), or None when the problem has none."""
    data, mask = problem.data, np.asarray(problem.mask) > 0
    if "commands" in data and isinstance(data["commands"], dict) and data["commands"]:
        columns = [np.asarray(v, dtype=np.float64) for v in data["commands"].values()]
    elif all(k in data for k in ("obs_az", "obs_el", "raw_az", "raw_el")):
        obs_el, raw_el = np.asarray(data["obs_el"]), np.asarray(data["raw_el"])
        columns = [np.asarray(data["obs_az"]) * np.cos(obs_el), obs_el,
                   np.asarray(data["raw_az"]) * np.cos(raw_el), raw_el]  # fmt: skip
    else:
        return None
    n = columns[0].shape[0]
    if any(c.shape != (n,) for c in columns) or mask.size % max(n, 1):
        return None
    used = mask.reshape(-1, n).any(axis=0)
    return np.stack(columns, axis=1)[used] * ARCSEC_PER_RAD


def replication(problem) -> Replication | None:
    """The readings of ``problem`` that repeat a pose (:class:`Replication`), or None when
    every used reading has a pose of its own (or the problem carries no poses)."""
    return _replication_of(_pose_coordinates(problem))


def run_replication(run) -> Replication | None:
    """:func:`replication` of a pointing run's unmasked stars (observed and raw positions),
    for the many-night fits, whose problems hold several nights."""
    used = ~np.asarray(run.masked, bool)
    obs_el, raw_el = np.asarray(run.obs_el)[used], np.asarray(run.raw_el)[used]
    columns = [np.asarray(run.obs_az)[used] * np.cos(obs_el), obs_el,
               np.asarray(run.raw_az)[used] * np.cos(raw_el), raw_el]  # fmt: skip
    return _replication_of(np.stack(columns, axis=1) * ARCSEC_PER_RAD)


def _replication_of(poses) -> Replication | None:
    """The readings among ``poses`` ``(n, k)`` arcsec that repeat another's pose."""
    if poses is None or len(poses) < 2 or not np.all(np.isfinite(poses)):
        return None
    first, second = _close_pairs(np.asarray(poses, dtype=np.float64), REPLICA_TOL_ARCSEC)
    if not len(first):
        return None
    parent = np.arange(len(poses))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(first.tolist(), second.tolist(), strict=True):
        a, b = root(i), root(j)
        if a != b:
            parent[max(a, b)] = min(a, b)
    distinct = len({root(i) for i in range(len(poses))})
    return Replication(len(poses), distinct)


#: candidate pairs compared at once by :func:`_close_pairs` (bounds its memory)
_PAIRS_PER_CHUNK = 1 << 20


def _close_pairs(poses: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``i < j`` of rows of ``poses`` within ``tol`` in every coordinate.

    A sweep over the rows sorted by one coordinate (the one giving the fewest candidates):
    only rows within ``tol`` in it are compared in the others. numpy only, since this runs
    in every fit and scipy's KD tree costs more to import than a run has poses to compare.
    """
    n = len(poses)
    rows = np.arange(n)
    best = None
    for column in poses.T:
        order = np.argsort(column, kind="stable")
        ranked = column[order]
        # nextafter: a difference of exactly tol stays in the window despite rounding
        ends = np.searchsorted(ranked, np.nextafter(ranked + tol, np.inf), side="right")
        count = ends - rows - 1
        if best is None or count.sum() < best[1].sum():
            best = order, count
    order, count = best
    if not count.sum():
        return np.zeros(0, int), np.zeros(0, int)
    ranked = poses[order]
    firsts, seconds = [], []
    bounds = np.searchsorted(np.cumsum(count), np.arange(0, count.sum(), _PAIRS_PER_CHUNK))
    for lo, hi in zip(bounds, [*bounds[1:], n], strict=True):
        i = np.repeat(rows[lo:hi], count[lo:hi])
        start = np.cumsum(count[lo:hi]) - count[lo:hi]
        j = i + 1 + np.arange(len(i)) - np.repeat(start, count[lo:hi])
        close = np.all(np.abs(ranked[i] - ranked[j]) <= tol, axis=1)
        firsts.append(order[i[close]]), seconds.append(order[j[close]])
    return np.concatenate(firsts), np.concatenate(seconds)


@dataclass(frozen=True)
class Verdict:
    """``trusted`` and the reasons it is not (empty when trusted); ``determination`` too."""

    trusted: bool
    reasons: tuple[str, ...]
    determination: Determination
    #: lines said whatever the verdict: the candidates dropped from the default free set
    notes: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return {"trusted": self.trusted, "reasons": list(self.reasons)}

    def text(self) -> str:
        """The console / report line(s)."""
        notes = "".join(f"\n  {n}" for n in self.notes)
        if self.trusted:
            return f"verdict: TRUSTED ({self.determination.text()}){notes}"
        return "verdict: NOT TRUSTED\n" + "\n".join(f"  - {r}" for r in self.reasons) + notes


def _rms(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x**2))) if x.size else 0.0


def _nominal_residuals(result) -> np.ndarray:
    """The residuals with every free term 0 (the nominal model), all entries (as the solve
    gave them, or evaluated here)."""
    if getattr(result, "nominal_residuals", None) is not None:
        return np.asarray(result.nominal_residuals)
    problem = result.problem
    return np.asarray(problem.residuals(np.zeros(problem.n_params)))


def _nominal(result, nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured residuals of the nominal model (``nominal``), and after the fit."""
    used = np.asarray(result.problem.mask) > 0
    return nominal[used], np.asarray(result.residuals)[used]


def _units_hint(result, nominal: np.ndarray) -> str:
    """A likely units mistake of the readout columns, or ''."""
    info = result.problem.info
    if info.readout_arcsec is None:
        return ""
    used = np.asarray(result.problem.mask) > 0
    readout = np.asarray(info.readout_arcsec)[used]
    predicted = readout - nominal[used]
    big = _rms(predicted)
    if big < 60.0:
        return ""
    ratio = _rms(readout) / big
    for unit, factor in (("degrees", ARCSEC_PER_DEG), ("radians", ARCSEC_PER_RAD)):
        if 1 / 3 <= ratio * factor <= 3:
            return (
                f" Hint: the readouts (RMS {_rms(readout):.3g}) are about 1/{factor:.0f} of what "
                f"the nominal model predicts (RMS {big:.3g} arcsec): the readout columns likely "
                f"hold {unit}, not arcsec; multiply them by {factor:.0f}."
            )
    return ""


def _domain_reason(result) -> str | None:
    names, value, units = result.names, np.asarray(result.value), result.units
    out = [
        (n, v)
        for n, v, u in zip(names, value, units, strict=True)
        if u == "arcsec" and not abs(v) <= SMALL_ANGLE_LIMIT_ARCSEC
    ]
    if not out:
        return None
    worst = max(abs(v) for _, v in out) / ARCSEC_PER_DEG
    listed = ", ".join(f"{n} = {v / ARCSEC_PER_DEG:+.3g}°" for n, v in out)
    return (
        f"{len(out)} fitted term(s) leave the small-angle domain of the error model "
        f"(|term| > {SMALL_ANGLE_LIMIT_ARCSEC:g} arcsec = 1°; up to {worst:.3g}°): {listed}. "
        "Error terms are misalignments of arcseconds to arcminutes: check the setup "
        "(--setup), that the command columns hold commanded angles in degrees and the "
        "readout columns the readouts in arcsec (swapped columns give terms like these)."
    )


def _plausible_reason(result) -> str | None:
    """Terms between the plausible size and the small-angle limit, on a mirror setup."""
    definition = result.problem.info.setup_definition or {}
    if definition.get("target") != "mirror":
        return None
    terms = zip(result.names, np.asarray(result.value), result.units, strict=True)
    low, high = PLAUSIBLE_LIMIT_ARCSEC, SMALL_ANGLE_LIMIT_ARCSEC
    big = [(n, v) for n, v, u in terms if u == "arcsec" and low < abs(v) <= high]
    if not big:
        return None
    listed = ", ".join(f"{n} = {v:+.6g} arcsec" for n, v in big)
    return (
        f"{len(big)} fitted term(s) are implausibly large for a misalignment "
        f"(|term| > {PLAUSIBLE_LIMIT_ARCSEC:g} arcsec = {PLAUSIBLE_LIMIT_ARCSEC / 3600:g}°, three "
        f"widths of the default prior of a term): {listed}. A constant offset of a readout or "
        "command column (a zero not set: the autocollimator's, or a turntable joint's, which "
        "the default free set holds at 0 as the reference) is absorbed by terms like these: "
        "check the zeros and subtract a known offset from its column, or hold the term at "
        "its known value (--fix)."
    )


def _explains_reason(result, scale: float, nominal: np.ndarray) -> str | None:
    before, after = _nominal(result, nominal)
    rms0, rms1 = _rms(before), _rms(after)
    if not (rms0 > scale and rms1 > EXPLAINS_LITTLE * rms0):
        return None
    return (
        f"the model explains little of the data: residual RMS {rms1:.4g} arcsec after the fit "
        f"against {rms0:.4g} arcsec before (readouts minus the nominal model), "
        f"{100 * rms1 / rms0:.0f}%. Random readouts, swapped columns, a wrong setup or wrong "
        "units look like this."
    )


def _sigma_reason(result) -> str | None:
    s2 = result.residual_variance
    if not result.problem.info.sigma_stated or s2 is None:
        return None
    if np.sqrt(s2) <= SIGMA_FACTOR:
        return None
    return (
        f"the residual scatter is {np.sqrt(s2):.3g} times the stated --sigma-arcsec "
        f"(more than {SIGMA_FACTOR:g}): the model misses part of the data, there are "
        "outliers (try --robust huber) or the stated sigma is too small"
    )


def _dropped(result) -> tuple[dict, ...]:
    return tuple(result.problem.info.dropped_terms or ())


def dropped_notes(dropped) -> tuple[str, ...]:
    """One line per candidate dropped from the default free set (``fit.json`` dicts)."""
    return tuple(f"dropped from the default free set (held at 0): {d['reason']}" for d in dropped)


def _bias_reason(result) -> str | None:
    dropped = _dropped(result)
    if not dropped or result.stderr is None:
        return None
    err = dict(zip(result.names, map(float, result.stderr), strict=True))
    scale = DROPPED_TERM_SCALE_ARCSEC
    parts = []
    for d in dropped:
        hits = sorted(((abs(a) * scale, k) for k, a in d["absorbed"].items()
                       if k in err and abs(a) * scale > err[k]), reverse=True)  # fmt: skip
        if hits:
            shifts = ", ".join(f"{k} by {b:.3g} arcsec (its standard error {err[k]:.3g})"
                               for b, k in hits)  # fmt: skip
            parts.append(f"{d['name']} would shift {shifts}")
    if not parts:
        return None
    return (
        f"{len(parts)} term(s) of the default free set were dropped (held at 0) because this "
        f"grid cannot separate them, and the kept terms absorb them: at {scale:g} arcsec (the "
        f"default prior's width of a term) {'; '.join(parts)}. Fix the dropped terms at "
        "known values (--fix), or measure poses that separate them (isp-jax design)."
    )


def _correlation_reason(result) -> str | None:
    corr, names = result.correlation, result.names
    if corr is None:
        return None
    corr = np.asarray(corr)
    pairs = [(names[i], names[j], corr[i, j]) for i in range(len(names))
             for j in range(i + 1, len(names)) if abs(corr[i, j]) >= CORRELATION_LIMIT]  # fmt: skip
    if not pairs:
        return None
    listed = ", ".join(f"{a} and {b} ({rho:+.5f})" for a, b, rho in pairs)
    return (
        f"{len(pairs)} pair(s) of free terms are correlated |ρ| >= {CORRELATION_LIMIT:g}: "
        f"{listed}. The grid determines little more than each pair's combination; an "
        "unmodelled effect moves the terms themselves 1/sqrt(1-ρ²) times as far. Free fewer "
        "terms (--free, --fix) or add poses that move them differently (isp-jax design)."
    )


def plausibility(result, *, require_arcsec: float | None = None) -> Verdict:
    """The verdict of a :class:`~isp_jax.fitting.FitResult` (see the module docstring)."""
    det = determined(result.names, result.units, result.stderr, require_arcsec=require_arcsec)
    reasons = []
    if not result.converged:
        reasons.append(f"the fit did not converge ({result.message})")
    ident = result.identifiability
    if not ident.identifiable:
        tip = f" Suggestion: {ident.suggestion}." if ident.suggestion else ""
        reasons.append(f"the free set is {ident.verdict.rstrip('.')}.{tip}")
    elif result.dof == 0 and result.converged:
        if not result.problem.info.refresh:  # a refresh says it in its own words
            reasons.append(
                f"exactly determined: {len(result.names)} free terms from as many residuals (0 "
                "degrees of freedom), so the data fit exactly and nothing is left to estimate "
                "the terms' errors or to check the fit; measure more or fit fewer terms"
            )
    elif not det.all_determined:
        reasons.append(det.text())
    nominal = _nominal_residuals(result)  # evaluated once, for the hint and the check
    hint = _units_hint(result, nominal)
    for reason in (_bias_reason(result), _correlation_reason(result)):
        if reason is not None:
            reasons.append(reason)
    for reason in (
        _domain_reason(result),
        _plausible_reason(result),
        _explains_reason(result, det.scale_arcsec, nominal),
        _sigma_reason(result),
    ):
        if reason is not None:
            reasons.append(reason + hint)
            hint = ""
    notes = dropped_notes(_dropped(result))
    repeated = replication(result.problem)
    if repeated is not None and repeated.factor > REPLICA_FACTOR:
        reasons.append(repeated.text())
    elif repeated is not None:
        notes += (f"note: {repeated.text()}",)
    reasons += list(result.problem.info.verdict_reasons)  # e.g. --terms auto's
    refresh_reasons, refresh_notes = refresh_check(result)
    reasons += refresh_reasons
    notes += tuple(refresh_notes)
    test = lack_of_fit(result)
    if test is not None and not test.adequate:
        reasons.append(f"the model misses a systematic error: {test.text()}, below "
                       f"{ALPHA:g}: the residuals scatter more than repeated readings of one "
                       "pose do. Free the missing terms, or check the setup")  # fmt: skip
    elif test is not None:
        notes = (*notes, test.text())
    return Verdict(not reasons, tuple(reasons), det, notes)


#: the false-alarm rate of a refresh's scatter check, and the degrees of freedom below
#: which the check is said to have little power
REFRESH_ALPHA, SMALL_DOF = 0.01, 5


def refresh_effective_terms(problem) -> float:
    """The number of terms a refresh's stars determined: the trace of the star rows' hat
    matrix of its (linear) problem, the prior rows' precision beside them. Each refitted
    term counts 1, a term under the carried prior the share of it the stars moved."""
    from isp_jax.fitting.linear import solve_linear

    n = problem.n_params
    base = np.asarray(problem.whitened(np.zeros(n)))
    jac = np.stack([base - np.asarray(problem.whitened(np.eye(n)[j])) for j in range(n)], axis=1)
    prior = np.asarray(problem.channels) == "prior"
    precision = jac[prior].T @ jac[prior]
    used = np.asarray(problem.mask)[~prior] > 0
    fit = solve_linear(jac[~prior], base[~prior], mask=used,
                       prior_precision=(precision + precision.T) / 2)  # fmt: skip
    return float(fit.effective_terms)


def refresh_check(result) -> tuple[list[str], tuple[str, ...]]:
    """A refresh (``fit --from MODEL``): its stars' scatter against the carried model's
    noise ``s`` (``problem.info.refresh``). With ``n`` star residuals and ``k`` the terms the
    stars determined (the refitted ones; under a prior refresh the trace of the star rows'
    hat matrix, :func:`refresh_effective_terms`, which counts each constrained term by the share the
    stars moved it; a carried sky model's harmonic scale ``rho`` when the night's stars
    determined it; the drift refresh's prior scale and noise, both estimated on the stars),
    ``dof = n - k`` and ``chi2 = RSS / s^2``: against ``chi2(dof)`` when
    the noise was given, ``F(dof, nu)`` of ``chi2 / dof`` when it was estimated with ``nu``
    degrees of freedom, at :data:`REFRESH_ALPHA` (one-sided; the held terms' own uncertainty
    is left out, which errs toward not trusted). Returns (reasons, notes): the failed check, and the
    check's numbers, a small dof and the sky coverage warning."""
    info = result.problem.info.refresh
    if not info:
        return [], ()
    from scipy import stats  # here, not at the top: a heavy import every other fit would pay

    notes = [info["coverage"]["warning"]] if (info.get("coverage") or {}).get("warning") else []
    problem = result.problem
    stars = (np.asarray(problem.channels) != "prior") & (np.asarray(problem.mask) > 0)
    refit = list(info.get("refit", ()))
    terms = len(refit)
    if info.get("constrained"):  # the stars moved the constrained terms by a share of each
        terms = refresh_effective_terms(problem)
        refit.append(f"the {len(info['constrained'])} constrained terms' share")
    extra = []
    # a carried sky model's harmonics rescaled on the night (rho) used a degree of the stars
    if ((info.get("carried_harmonics") or {}).get("persistence") or {}).get("rho_data") is not None:
        extra.append("the harmonics' scale rho")
    if (info.get("prior_scale") or {}).get("method") in ("maximum likelihood", "integrated"):
        extra += ["the prior scale k", "the stars' noise s"]  # estimated on the stars
    refit += extra
    n = int(stars.sum())
    k = terms + len(extra)
    dof = n - k
    if float(dof).is_integer():
        dof = int(dof)
    noise = info.get("model_noise")
    if not result.converged:
        return [], tuple(notes)
    if dof <= 0:
        names = ", ".join(refit)
        return [f"exactly determined: the {k:.3g} refitted terms ({names}) from the {n} residuals "
                f"of {n // 2} star(s), 0 degrees of freedom: the stars are fitted exactly and "
                "nothing is left to check the refresh against the model's noise; observe more "
                "stars"], tuple(notes)  # fmt: skip
    if noise is None:
        notes.append("the carried model records no noise: the refresh scatter is not checked "
                     "against it")  # fmt: skip
        return [], tuple(notes)
    r = np.asarray(result.residuals)[stars]
    s = float(noise["sigma_arcsec"])
    chi2 = float(np.sum(r**2)) / s**2
    nu = noise.get("dof")
    if noise.get("statistic") != "given" and nu:
        p, law = float(stats.f.sf(chi2 / dof, dof, nu)), f"F({dof:.3g}, {nu})"
    else:
        p, law = float(stats.chi2.sf(chi2, dof)), f"chi2({dof:.3g})"
    scatter = float(np.sqrt(np.sum(r**2) / dof))
    numbers = (f"refresh scatter {scatter:.3g} arcsec per coordinate on {n // 2} stars against "
               f"the model's noise {s:.3g} arcsec: chi2 {chi2:.3g} on {dof:.3g} dof, {law}, "
               f"p = {p:.2g}")  # fmt: skip
    if dof < SMALL_DOF:
        notes.append(f"only {dof:.3g} degree(s) of freedom after the {k:.3g} refitted terms: the "
                     "scatter check has little power; observe more stars")  # fmt: skip
    if p < REFRESH_ALPHA:
        return [f"the refreshed model does not fit its stars at the model's noise: {numbers} "
                f"< {REFRESH_ALPHA:g}; the carried terms do not hold on this night (refit "
                "more terms, or fit the night afresh)"], tuple(notes)  # fmt: skip
    notes.append(f"{numbers} >= {REFRESH_ALPHA:g}: consistent")
    return [], tuple(notes)
