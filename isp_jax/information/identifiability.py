"""Which free terms a grid can separate: the rank rule and the named combinations.

Method. ``J`` is the Jacobian of the whitened residuals (``mask·r/σ``,
:mod:`isp_jax.information.jacobian`) with respect to the free terms at the
solution. Each column is divided by its norm (a term's overall sensitivity
says nothing about whether it can be told apart from the others, and
arcsec-scaled terms differ by orders of magnitude in sensitivity), giving
``J_s``. Its singular values, relative to the largest, decide the rank:

    rank = #{ i : s_i / s_max > rtol },   rtol = 1e-6 by default.

A relative singular value of 1e-6 means that some combination of terms is
determined 10^6 times worse than the best-determined one: for calibration
purposes such a combination is not separable, whatever a numerical-rank
rule would say. Zero columns (terms the data do not see at all) count as
rank-deficient too, and so do columns below ``UNSEEN_RTOL`` = 1e-14 of the largest
column norm (rounding noise of a term that does not act on the readouts, whose scaled
column would otherwise look independent). This is the rank rule of the whole package: the
covariance of :mod:`isp_jax.information.covariance` (single fits, batch fits, the
posterior's start) is reported only when it holds.

Named combinations. The terms are taken in their given order and a term is
kept when the scaled columns of the terms kept so far plus its own still
have a smallest relative singular value above ``rtol``. Each term left out
is then written as a combination of the kept ones, ``J_j = Σ_k c_k J_k``,
which is the null-space direction ``e_j - Σ_k c_k e_k`` in physical units:
moving the terms along it leaves every residual unchanged (to first order).
The report names these directions, says which combination the data do fix,
and suggests fixing the terms left out (or freeing fewer terms).

Dropped terms. When a default free set leaves a candidate out
(:func:`dropped_terms`), the candidate is not zero in the gimbal, only held at
zero: the kept terms absorb it. To first order a dropped term of size ``x``
moves the least-squares estimate of each kept term ``k`` by ``a_k·x``, where
``a = (J_kᵀJ_k)⁻¹J_kᵀJ_j`` (physical units) regresses the dropped column on the
kept ones; ``a`` is what :class:`DroppedTerm` records as ``absorbed``, and the
plausibility verdict weighs it against the kept terms' standard errors.

Determined. Rank says only that the terms can be told apart, not that the data
pin them down: a term is *determined* when its standard error is at most a
scale, the user's ``require_arcsec`` (``--require-arcsec S``) or else
:data:`DETERMINED_SCALE_ARCSEC` = 60 arcsec (one arcminute: a calibration whose
terms are known no better than that does not improve a gimbal whose errors are
arcminutes). A drift rate (``arcsec/hour``, ``arcsec/deg C``, ...: a term's change per
unit of a covariate) is judged by its change over one unit of its covariate, against the
same scale. Terms in other units are not judged. Fit, batch fits,
the posterior and the design share this rule (:func:`determined`); the
plausibility verdict (:mod:`isp_jax.fitting.verdict`) states the scale used.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from isp_jax.errors import InputError
from isp_jax.outputs import json_number

__all__ = [
    "Determination",
    "determined",
    "DETERMINED_SCALE_ARCSEC",
    "Combination",
    "Identifiability",
    "analyse",
    "select_independent",
    "DEFAULT_RTOL",
    "UNSEEN_RTOL",
    "DroppedTerm",
    "dropped_terms",
]

DEFAULT_RTOL = 1e-6
#: a column whose norm is below this fraction of the largest one is a term the data do not see
UNSEEN_RTOL = 1e-14
#: standard error (arcsec) above which a term is not determined, unless the user states one
DETERMINED_SCALE_ARCSEC = 60.0
# Coefficients below this fraction of the largest are dropped from a combination.
_COEF_DROP = 1e-6


@dataclass(frozen=True)
class Combination:
    """A direction in term space the data cannot see.

    ``equivalent[k] = c_k``: changing the term ``dependent`` by ``x`` changes the
    residuals exactly as changing each ``k`` by ``c_k·x`` does (to first order),
    so only the combinations ``k + c_k·dependent`` are determined and the null
    direction is ``e_dependent - Σ c_k e_k`` (physical units). ``dependent`` is
    the term suggested for fixing. An empty ``equivalent`` means the term has
    no effect on the readouts at all.
    """

    dependent: str
    equivalent: dict[str, float]

    @property
    def names(self) -> tuple[str, ...]:
        return (self.dependent, *self.equivalent)

    @property
    def direction(self) -> dict[str, float]:
        """The null-space direction, by name (largest magnitude 1)."""
        raw = {self.dependent: 1.0} | {k: -c for k, c in self.equivalent.items()}
        big = max(abs(v) for v in raw.values())
        return {k: v / big for k, v in raw.items()}

    def text(self) -> str:
        """E.g. ``"ac_zero_az + turntable_az_zero cannot be separated: ac_zero_az acts on
        the readouts like -turntable_az_zero"``."""
        if not self.equivalent:
            return f"{self.dependent} has no effect on the readouts of this grid"
        like = " ".join(
            f"{'-' if c < 0 else '+'} {_coef(abs(c))}{k}" for k, c in self.equivalent.items()
        )
        like = like[2:] if like.startswith("+ ") else "-" + like[2:]
        return (
            f"{' + '.join(self.names)} cannot be separated: {self.dependent} acts on the "
            f"readouts like {like}"
        )

    def to_json(self) -> dict:
        return {
            "dependent": self.dependent,
            "equivalent": dict(self.equivalent),
            "direction": self.direction,
            "text": self.text(),
        }


def _coef(c: float) -> str:
    """A positive coefficient for text: '' for 1, else 4 significant digits and '·'."""
    return "" if np.isclose(c, 1.0, rtol=1e-4) else f"{c:.4g}·"


@dataclass(frozen=True)
class Identifiability:
    """Verdict on whether the free terms are separable from the grid.

    Attributes:
        identifiable: True when the column-scaled Jacobian has full rank.
        rank: its rank at tolerance ``rtol`` (relative to the largest singular value).
        names: the free terms, in order.
        singular_values: of the column-scaled whitened Jacobian, descending.
        condition_number: ``s_max / s_min`` of those (inf when ``s_min == 0``).
        rtol: the rank tolerance used.
        combinations: the non-separable directions, one per missing rank.
        verdict: one sentence for reports.
        suggestion: what to fix or free instead (empty when identifiable).
    """

    identifiable: bool
    rank: int
    names: tuple[str, ...]
    singular_values: np.ndarray
    condition_number: float
    rtol: float
    combinations: tuple[Combination, ...] = field(default_factory=tuple)
    verdict: str = ""
    suggestion: str = ""

    @property
    def unseparated(self) -> tuple[str, ...]:
        """The terms that take part in a non-separable combination, in ``names`` order."""
        inside = {n for c in self.combinations for n in c.names}
        return tuple(n for n in self.names if n in inside)

    def to_json(self) -> dict:
        return {
            "identifiable": self.identifiable,
            "rank": self.rank,
            "n_params": len(self.names),
            "singular_values": [float(s) for s in self.singular_values],
            "condition_number": json_number(self.condition_number),
            "rtol": self.rtol,
            "combinations": [c.to_json() for c in self.combinations],
            "verdict": self.verdict,
            "suggestion": self.suggestion,
        }


def _scale_columns(jac: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(jac, axis=0)
    norms = np.where(norms > UNSEEN_RTOL * np.max(norms, initial=0.0), norms, 0.0)
    safe = np.where(norms > 0, norms, 1.0)
    return jac / safe, norms


def _relative_smallest(cols: np.ndarray) -> float:
    s = np.linalg.svd(cols, compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def _greedy_keep(jac_s: np.ndarray, norms: np.ndarray, rtol: float) -> list[int]:
    """Columns kept in order: each one only if the kept set stays above ``rtol``."""
    kept: list[int] = []
    for j in range(jac_s.shape[1]):
        if norms[j] > 0 and _relative_smallest(jac_s[:, [*kept, j]]) > rtol:
            kept.append(j)
    return kept


def _greedy_split(jac_s: np.ndarray, norms: np.ndarray, rtol: float):
    """Left-out columns ``(j, kept, coefficients of column j on the kept columns)``."""
    kept = _greedy_keep(jac_s, norms, rtol)
    left_out = []
    for j in range(jac_s.shape[1]):
        if j in kept:
            continue
        if norms[j] == 0 or not kept:
            left_out.append((j, (), np.zeros(0)))
            continue
        c, *_ = np.linalg.lstsq(jac_s[:, kept], jac_s[:, j], rcond=None)
        left_out.append((j, tuple(kept), c))
    return left_out


def select_independent(jacobian, names, *, rtol: float = DEFAULT_RTOL) -> tuple[str, ...]:
    """The terms of ``names``, in order, kept by the greedy rule of the module docstring.

    A term is kept when the column-scaled Jacobian of the kept terms plus it
    has smallest/largest singular value above ``rtol``.
    """
    jac_s, norms = _scale_columns(np.asarray(jacobian, dtype=np.float64))
    return tuple(names[j] for j in _greedy_keep(jac_s, norms, rtol))


@dataclass(frozen=True)
class DroppedTerm:
    """A candidate of a default free set that the grid cannot separate, held at zero.

    ``absorbed[k] = a_k``: a true value ``x`` (arcsec) of the dropped term moves the
    fitted kept term ``k`` by ``a_k·x`` to first order (module docstring), empty when the
    term has no effect on the readouts. ``relative_singular_value``: the smallest
    relative singular value of the kept terms' scaled columns with this one added
    (0 when it has no effect), which fell at or below ``rtol``.
    """

    name: str
    absorbed: dict[str, float]
    relative_singular_value: float
    rtol: float

    @property
    def reason(self) -> str:
        """Why it was dropped: which combination the grid cannot separate."""
        if not self.absorbed:
            return f"{self.name} has no effect on the readouts of this grid"
        text = Combination(self.name, self.absorbed).text()
        return (
            f"{text} (smallest relative singular value {self.relative_singular_value:.2g} "
            f"with it, at most {self.rtol:g})"
        )

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "reason": self.reason,
            "absorbed": dict(self.absorbed),
            "relative_singular_value": self.relative_singular_value,
        }

    @classmethod
    def from_json(cls, obj: dict, rtol: float) -> DroppedTerm:
        return cls(obj["name"], dict(obj["absorbed"]), obj["relative_singular_value"], rtol)


def dropped_terms(jacobian, names, kept, *, rtol: float = DEFAULT_RTOL):
    """The :class:`DroppedTerm` of each name not in ``kept`` (Jacobian columns by ``names``)."""
    jac = np.asarray(jacobian, dtype=np.float64)
    jac_s, norms = _scale_columns(jac)
    idx = [names.index(k) for k in kept]
    out = []
    for j, name in enumerate(names):
        if name in kept:
            continue
        if norms[j] == 0 or not idx:
            out.append(DroppedTerm(name, {}, 0.0, rtol))
            continue
        c, *_ = np.linalg.lstsq(jac_s[:, idx], jac_s[:, j], rcond=None)
        a = norms[j] * c / norms[idx]  # scaled columns back to physical units
        big = float(np.max(np.abs(a)))
        absorbed = {names[k]: float(v) for k, v in zip(idx, a, strict=True)
                    if abs(v) > _COEF_DROP * big}  # fmt: skip
        out.append(DroppedTerm(name, absorbed, _relative_smallest(jac_s[:, [*idx, j]]), rtol))
    return tuple(out)


def _combination(j, c_scaled, kept, names, norms) -> Combination:
    # J_j = Σ c_k J_k in scaled columns is, in physical columns,
    # J_j = Σ (norm_j c_k / norm_k) J_k.
    if norms[j] == 0:
        return Combination(dependent=names[j], equivalent={})
    phys = {names[k]: norms[j] * ck / norms[k] for k, ck in zip(kept, c_scaled, strict=True)}
    big = max(abs(v) for v in phys.values())
    equivalent = {n: float(v) for n, v in phys.items() if abs(v) > _COEF_DROP * big}
    return Combination(dependent=names[j], equivalent=equivalent)


def analyse(jacobian, names, *, rtol: float = DEFAULT_RTOL) -> Identifiability:
    """Identifiability of ``names`` from the whitened Jacobian ``(n_residuals, n_params)``."""
    jac = np.asarray(jacobian, dtype=np.float64)
    names = tuple(names)
    if jac.ndim != 2 or jac.shape[1] != len(names):
        raise ValueError(f"jacobian shape {jac.shape} does not match {len(names)} names")
    jac_s, norms = _scale_columns(jac)
    s = np.linalg.svd(jac_s, compute_uv=False) if jac.size else np.zeros(0)
    s_max = s[0] if s.size else 0.0
    rank = int(np.sum(s > rtol * s_max)) if s_max > 0 else 0
    cond = float(s_max / s[-1]) if s.size and s[-1] > 0 else float("inf")
    if rank == len(names):
        return Identifiability(True, rank, names, s, cond, rtol, (), _verdict_ok(names, cond))
    left_out = _greedy_split(jac_s, norms, rtol)
    combos = tuple(_combination(j, c, kept, names, norms) for j, kept, c in left_out)
    return Identifiability(
        False,
        rank,
        names,
        s,
        cond,
        rtol,
        combos,
        _verdict_bad(names, rank, combos),
        _suggestion(combos, len(names) - rank),
    )


def _verdict_ok(names, cond: float) -> str:
    return (
        f"all {len(names)} free terms are identifiable from this grid "
        f"(condition number of the column-scaled Jacobian {cond:.3g})"
    )


def _verdict_bad(names, rank: int, combos) -> str:
    lines = "; ".join(c.text() for c in combos)
    return (
        f"NOT identifiable: the grid determines only {rank} of {len(names)} free terms; "
        f"{lines}. Standard errors and correlations are not reported."
    )


def _suggestion(combos, missing: int) -> str:
    if len(combos) < missing:
        return (
            f"{missing} combination(s) of the free terms are not separable; free fewer terms "
            "or add poses that move them differently"
        )
    to_fix = ", ".join(c.dependent for c in combos)
    return f"fix {to_fix} (e.g. at 0 arcsec) or leave it out of the free set"


@dataclass(frozen=True)
class Determination:
    """Which free terms the data determine: standard error <= ``scale_arcsec``.

    ``stated`` is True when the scale is the user's ``require_arcsec``;
    ``undetermined`` maps each term that fails to its standard error (``inf``
    when none can be given: the term is not identifiable).
    """

    scale_arcsec: float
    stated: bool
    undetermined: dict[str, float]
    judged: tuple[str, ...]
    #: the unit of each undetermined term (arcsec unless it is a drift rate)
    units: dict[str, str] = field(default_factory=dict)

    @property
    def all_determined(self) -> bool:
        return not self.undetermined

    def scale_text(self) -> str:
        said = "--require-arcsec" if self.stated else "default; --require-arcsec S sets another"
        return f"standard error <= {self.scale_arcsec:g} arcsec, {said}"

    def text(self) -> str:
        if not self.undetermined:
            return f"all {len(self.judged)} free terms are determined ({self.scale_text()})"
        terms = ", ".join(
            f"{n} ± {e:.3g} {self.units.get(n, 'arcsec')}"
            if np.isfinite(e)
            else f"{n} (no error: not identifiable)"
            for n, e in self.undetermined.items()
        )
        return (
            f"{len(self.undetermined)} of {len(self.judged)} free terms are not determined "
            f"({self.scale_text()}): {terms}"
        )

    def to_json(self) -> dict:
        return {
            "scale_arcsec": self.scale_arcsec,
            "scale_stated": self.stated,
            "all_determined": self.all_determined,
            "undetermined": {n: json_number(e) for n, e in self.undetermined.items()},
            "text": self.text(),
        }


def determined(names, units, stderr, *, require_arcsec: float | None = None) -> Determination:
    """The determined rule (module docstring) for standard errors ``stderr``.

    ``stderr`` may be ``None`` (nothing could be reported: every term fails)
    or hold ``inf``/NaN for terms without an error.
    """
    if require_arcsec is not None and not (np.isfinite(require_arcsec) and require_arcsec > 0):
        raise InputError(f"require_arcsec must be a positive number (arcsec), got {require_arcsec}")
    scale = DETERMINED_SCALE_ARCSEC if require_arcsec is None else float(require_arcsec)
    errors = np.full(len(names), np.inf) if stderr is None else np.asarray(stderr, dtype=float)
    judged = tuple(n for n, u in zip(names, units, strict=True) if _judged_unit(u))
    bad = {
        n: float(e) if np.isfinite(e) else float("inf")
        for n, u, e in zip(names, units, errors, strict=True)
        if _judged_unit(u) and not e <= scale
    }
    unit_of = {n: u for n, u in zip(names, units, strict=True) if n in bad}
    return Determination(scale, require_arcsec is not None, bad, judged, unit_of)


def _judged_unit(unit: str) -> bool:
    """Arcsec, or a drift rate in arcsec per unit of a covariate (module docstring)."""
    return unit == "arcsec" or str(unit).startswith("arcsec/")
