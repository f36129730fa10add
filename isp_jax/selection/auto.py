"""What ``isp-jax fit`` does with a pointing run before and after the fit.

- :func:`plan`: apply ``--mask LINE,...``, and turn ``--terms auto[:BASE]`` into
  the selected term list (:func:`isp_jax.selection.selection.select_terms`);
- :func:`flag_outliers`: TPOINT-style k-sigma flagging: stars whose on-sky
  residual ``sqrt(r_A^2 + r_E^2)`` exceeds ``k`` population SDs;
- :func:`annotate`: record the selection and the rejected stars in the
  Problem's ``info`` (the fit report turns them into ``fit.json`` fields).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun, mask_lines
from isp_jax.kinds import mount_of
from isp_jax.models.tpoint.terms import split_fixed
from isp_jax.pointing.sky_statistics import sky_stats
from isp_jax.selection.selection import (
    DEFAULT_ORDER,
    WORSE_ALPHA,
    Selection,
    out_of_sample,
    select_terms,
)

__all__ = ["Plan", "plan", "METHOD_WORDS", "flag_outliers", "reject", "annotate", "AUTO",
           "STEPWISE", "worse_than_standard", "out_of_sample_line", "method_word",
           "method_worse_than_standard", "method_line", "within_noise_text"]  # fmt: skip

AUTO = "auto"
#: the ``--terms`` words of the methods (``stepwise`` is the LOO stepwise selection)
METHOD_WORDS = ("auto", "smooth", "fdr", "stepwise")
#: the fewest stars ``--terms auto|smooth|fdr`` scores out of sample
MIN_METHOD_STARS = 10
#: the ``--terms`` word of the LOO stepwise selection (:mod:`isp_jax.selection.selection`)
STEPWISE = "stepwise"


@dataclass(frozen=True)
class Plan:
    """A pointing run ready to fit: the (masked) run, the term list, the selection if any."""

    run: PointingRun
    terms: str | None
    selection: Selection | None = None
    rejected: list = field(default_factory=list)
    fixed: dict = field(default_factory=dict)
    method: dict | None = None


def parse_lines(text: str | None) -> list[int]:
    """``"12,40"`` -> ``[12, 40]`` (file lines); InputError when not integers."""
    if not text:
        return []
    try:
        return [int(w) for w in text.split(",") if w.strip()]
    except ValueError:
        raise InputError(f"mask (the command line's --mask): expected comma-separated line "
                         f"numbers, got {text!r}") from None  # fmt: skip


def plan(run: PointingRun, terms: str | None, *, mask: str | None = None, score: str = "loo",
         order: int = DEFAULT_ORDER, products: bool = True) -> Plan:  # fmt: skip
    """Mask the ``mask`` lines, then resolve ``terms`` (``auto``, ``auto:IA,IE,...`` or a list).

    ``order`` and ``products`` choose the harmonics among the candidates
    (:func:`isp_jax.selection.selection.candidate_terms`).
    """
    run = mask_lines(run, parse_lines(mask)) if mask else run
    word = method_word(terms)
    if word is None:
        return Plan(run, terms)
    if order < 1:
        raise InputError(f"the harmonic order must be at least 1, got {order}")
    _, _, base_text = terms.partition(":")
    base, held = split_fixed(base_text) if base_text.strip() else (("IA", "IE"), ())
    if mount_of(run).equatorial and not base_text.strip():
        base = ("IH", "ID")
    if word != STEPWISE:
        return _method_plan(run, word, base, held, order)
    selection = select_terms(run, base=base, order=order, products=products, score=score)
    selection = out_of_sample(run, selection)
    chosen = ",".join([*selection.names, *(f"={h}" for h in held)])
    return Plan(run, chosen, selection)


def method_word(terms: str | None) -> str | None:
    """The method a ``--terms`` value names (``auto``, ``smooth``, ``fdr``, ``stepwise``,
    each optionally ``:BASE``), or None for a term list."""
    if terms is None:
        return None
    word = terms.strip().lower().partition(":")[0].strip()
    return word if word in METHOD_WORDS else None


def _method_plan(run, word, base, held, order) -> Plan:
    """The plan of ``--terms smooth|fdr|auto`` (:mod:`isp_jax.selection.model_plan`)."""
    # the methods' machinery (choice, sky model, FDR) is imported only when one is asked:
    # every plain fit passes through plan()
    from isp_jax.selection.model_plan import method_plan

    if run.n_used < MIN_METHOD_STARS:  # the inner folds of the nested LOO fit 8 terms
        raise InputError(f"--terms {word}: {run.n_used} stars; the out-of-sample scores need"
                         f" at least {MIN_METHOD_STARS} (fit a term list instead)")  # fmt: skip
    found = method_plan(run, word, base=base, held=held, order=order)
    chosen = ",".join([*found.terms, *(f"={h}" for h in held)])
    return Plan(found.run, chosen, fixed={k: v for k, v in found.fixed.items() if k not in held},
                method=found.meta)  # fmt: skip


def flag_outliers(r_az, r_el, popn_sd: float, k: float, masked=None, lines=None) -> list[dict]:
    """Stars whose on-sky residual exceeds ``k`` popn SDs, largest first (masked ones skipped).

    Returns ``{"index", "line", "residual_arcsec", "in_sd"}`` dicts.
    """
    r_az, r_el = np.asarray(r_az), np.asarray(r_el)
    size = np.hypot(r_az, r_el)
    skip = np.zeros(size.shape, bool) if masked is None else np.asarray(masked, bool)
    if not (np.isfinite(popn_sd) and popn_sd > 0):
        return []
    found = np.flatnonzero((size > k * popn_sd) & ~skip)
    found = found[np.argsort(-size[found])]
    return [
        {"index": int(i), "line": None if lines is None else int(lines[i]),
         "residual_arcsec": float(size[i]), "in_sd": float(size[i] / popn_sd)}
        for i in found
    ]  # fmt: skip


def reject(run: PointingRun, problem, theta, k: float) -> tuple[PointingRun, list[dict]]:
    """Flag stars beyond ``k`` popn SDs at ``theta`` (``--reject K``) and mask them in the run."""
    if not (np.isfinite(k) and k > 0):
        raise InputError(f"reject (the command line's --reject K): K must be a positive number "
                         f"of popn SDs, got {k!r}")  # fmt: skip
    residuals = np.asarray(problem.residuals(np.asarray(theta, dtype=np.float64)))
    channels = np.asarray(problem.channels)  # stars' az and el (a prior's rows follow)
    stats = sky_stats(problem, theta)
    flagged = flag_outliers(residuals[channels == "az"], residuals[channels == "el"],
                            stats["popn_sd_arcsec"], k, masked=run.masked,
                            lines=run.lines)  # fmt: skip
    masked = run.masked.copy()
    masked[[f["index"] for f in flagged]] = True
    return dataclasses.replace(run, masked=masked), flagged


def annotate(problem, plan: Plan, rejected: list[dict] | None = None, k: float | None = None):
    """``problem`` with the selection and the rejected stars in its ``info`` (for the report)."""
    changes, reasons = {}, list(problem.info.verdict_reasons)
    if plan.selection is not None:
        changes["selection"] = plan.selection.to_json()
        reasons.append(worse_than_standard(plan.selection))
    if plan.method is not None:
        changes["sky_model"] = plan.method
        reasons.append(method_worse_than_standard(plan.method))
    if rejected is not None:
        changes["rejected"] = {"k_sigma": k, "stars": rejected}
    return problem.with_info(**changes, verdict_reasons=tuple(r for r in reasons if r))


def worse_than_standard(selection: Selection) -> str | None:
    """The verdict's reason when the selection predicts worse out of sample (nested LOO)
    than the standard terms (their LOO) by more than its noise (the paired test of
    :func:`~isp_jax.selection.selection.paired_comparison`), else None; None too when it
    chose them."""
    if set(selection.names) == set(selection.standard_terms):
        return None
    paired = selection.paired()
    if paired is None or not paired["worse_beyond_noise"]:
        return None
    return (
        f"the selected terms predict worse out of sample than the standard terms: the selection"
        f" redone without each star predicts it to {selection.nested_loo_rms_arcsec:.3f} arcsec"
        f" RMS (nested LOO), the standard terms to {selection.standard_loo_rms_arcsec:.3f}"
        f" (LOO), {_paired_text(paired)}; fit the standard terms (--terms without auto) or"
        " observe more stars"
    )


def method_worse_than_standard(record: dict) -> str | None:
    """The verdict's reason when a method (``--terms auto|smooth|fdr``) predicts worse out of
    sample (nested LOO) than the standard terms (their exact LOO, the same stars) by more than
    its noise (``record["worse_beyond_noise"]``, the paired test of
    :func:`~isp_jax.selection.selection.paired_comparison`), unless it chose them."""
    if record.get("chosen") == "standard" or not record.get("worse_beyond_noise"):
        return None
    return (
        f"--terms {record['method']} predicts worse out of sample than the standard terms: the"
        f" procedure redone without each star predicts it to"
        f" {record['nested_loo_rms_arcsec']:.3f} arcsec RMS (nested LOO), the standard terms"
        f" to {record['standard_loo_rms_arcsec']:.3f} (LOO), {_paired_text(record)}; fit the"
        " standard terms or observe more stars"
    )


def _paired_text(paired: dict) -> str:
    """The paired comparison in words: the mean difference of squared errors, its SE, t, p."""
    mean, se = paired["paired_difference_arcsec2"], paired["paired_difference_se_arcsec2"]
    if mean is None or se is None:  # an infinite error
        return "a fit without some star rank deficient"
    return (
        f"the same stars' squared errors {mean:+.4g} ± {se:.2g} arcsec² apart on average"
        f" (paired t = {paired['paired_t']:.2f}, one-sided p = {paired['paired_p_value']:.3f})"
    )


def within_noise_text(paired: dict) -> str | None:
    """The note of a procedure worse than the standard terms out of sample but within its
    noise (no verdict reason), else None."""
    mean = paired.get("paired_difference_arcsec2")
    if mean is None or not mean > 0 or paired.get("worse_beyond_noise"):
        return None
    return (
        f"worse than the standard terms out of sample only within noise: {_paired_text(paired)}"
        f", not worse beyond the one-sided {WORSE_ALPHA:g} level"
    )


def method_line(record: dict) -> str:
    """The terminal's line of a method's choice and its out-of-sample figures."""
    text = f"--terms {record['method']}: {record['chosen']}"
    if record.get("smooth_weight") == 0.0:
        text += (f" (REML's test of harmonics beyond the standard terms: p ="
                 f" {record['structure_test']['p_value']:.3f}, no evidence of them: the sky"
                 " model's weight 0)")  # fmt: skip
    elif record.get("smooth_weight") is not None:
        test = record["structure_test"]
        text += (f" (REML's test of harmonics beyond the standard terms: p ="
                 f" {test['p_value']:.3f}; the sky model's weight {record['smooth_weight']:.2f},"
                 " 0 where the test does not reject at 10 %, 1 where it does, ramped across"
                 " the Monte Carlo interval of its critical value)")  # fmt: skip
    if record.get("nested_loo_rms_arcsec") is not None:
        text += (f"; out of sample {record['nested_loo_rms_arcsec']:.3f} arcsec (nested LOO),"
                 f" the standard terms' LOO {record['standard_loo_rms_arcsec']:.3f}; leave"
                 f" {record['blocks']} blocks out {record['leave_block_out_rms_arcsec']:.3f}"
                 f" against {record['standard_leave_block_out_rms_arcsec']:.3f}")  # fmt: skip
    note = within_noise_text(record)
    return text if note is None else f"{text}; {note}"


def out_of_sample_line(selection: dict) -> str | None:
    """The terminal's line with the in-sample and out-of-sample figures of a selection."""
    nested = selection.get("nested_loo_rms_arcsec")
    if nested is None:
        return None
    last = selection["selection_path"][-1]
    standard = selection.get("standard_loo_rms_arcsec")
    note = within_noise_text(selection) if "paired_t" in selection else None
    return (
        f"--terms auto: {len(selection['selected_terms'])} terms, in sample sky RMS"
        f" {last['sky_rms_arcsec']:.3f} and LOO {last['loo_rms_arcsec']:.3f} arcsec; out of"
        f" sample (selection redone without each star) {nested:.3f} arcsec"
        + ("" if standard is None else f", the standard terms' LOO {standard:.3f}")
        + ("" if note is None else f"; {note}")
    )
