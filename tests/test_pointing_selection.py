"""--terms auto: exact leave-one-star-out RMS, BIC, forward/backward selection; .mod files."""

from pathlib import Path

import numpy as np
import pytest

from isp_jax.errors import InputError
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod, write_mod
from isp_jax.models.tpoint.terms import lookup
from isp_jax.selection.auto import flag_outliers, plan
from isp_jax.selection.selection import (
    _gain_is_real,
    _loo_trials,
    _solve,
    _trial_scores,
    bic,
    candidate_terms,
    design,
    loo_rms,
    product_harmonic_names,
    select_terms,
)

MMT = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"
EIGHT = ["IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX"]


@pytest.fixture(scope="module")
def run():
    return read_tpoint(MMT)


def _brute_force_errors(matrix, target):
    """Refit without each star (both of its rows), predict its two residuals: numpy lstsq."""
    n = target.size // 2
    errors = []
    for i in range(n):
        keep = np.ones(2 * n, bool)
        keep[[i, n + i]] = False
        theta = np.linalg.lstsq(matrix[keep], target[keep], rcond=None)[0]
        left = target[[i, n + i]] - matrix[[i, n + i]] @ theta
        errors.append(np.sum(left**2))
    return np.array(errors)


def _brute_force_loo(matrix, target):
    return float(np.sqrt(np.mean(_brute_force_errors(matrix, target))))


def test_hat_matrix_loo_equals_refitting_without_each_star(run):
    matrix, target = design(run, [*EIGHT, "HASA2", "HECE2"])
    np.testing.assert_allclose(loo_rms(matrix, target), _brute_force_loo(matrix, target),
                               rtol=1e-10)  # fmt: skip


def test_bic_definition_and_rank_deficiency(run):
    matrix, target = design(run, EIGHT)
    residual = target - matrix @ np.linalg.lstsq(matrix, target, rcond=None)[0]
    n = target.size
    np.testing.assert_allclose(
        bic(matrix, target), n * np.log(residual @ residual / n) + 8 * np.log(n)
    )
    twin, _ = design(run, ["IA", "IE", "ECEC", "HECE"])  # HECE is ECEC: dE = cos E
    assert loo_rms(twin, target) == float("inf") and bic(twin, target) == float("inf")


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_auto_model_predicts_better_than_the_eight_terms_on_mmt(run):
    matrix, target = design(run, EIGHT)
    eight = loo_rms(matrix, target)
    np.testing.assert_allclose(eight, 0.9876, atol=1e-4)  # measured; sky RMS 0.9319
    chosen = select_terms(run)
    assert chosen.names[:2] == ("IA", "IE") and "AW" in chosen.names and "AN" in chosen.names
    # measured 0.981, 8 terms (IA IE AW NPAE HESE3 AN CA ECES): one harmonic passes the
    # harmonics' stopping rule (3.85 paired SEs)
    assert chosen.loo_rms_arcsec < eight and len(chosen.names) <= 80 // 3
    steps = [p["loo_rms_arcsec"] for p in chosen.path]
    assert all(b < a for a, b in zip(steps, steps[1:], strict=False))  # every step improved
    forced = select_terms(run, base=EIGHT)
    assert forced.names[:8] == tuple(EIGHT) and forced.loo_rms_arcsec <= eight
    by_bic = select_terms(run, score="bic")
    # BIC has no one-standard-error rule (module docstring): every step lowers it
    assert by_bic.names[:2] == ("IA", "IE") and by_bic.to_json()["selection_score"] == "bic"
    values = [p["score"] for p in by_bic.path]
    assert all(b < a for a, b in zip(values, values[1:], strict=False))
    with pytest.raises(InputError, match="score"):
        select_terms(run, score="aic")


def test_plan_resolves_auto_with_a_base_and_fixed_terms(run):
    p = plan(run, "stepwise:IA,IE,=TX", order=1)
    assert p.terms.endswith("=TX") and p.selection.base == ("IA", "IE")
    assert all(not n[-1].isdigit() for n in p.selection.names)  # order 1: no multiples
    single = plan(run, "stepwise", order=2, products=False).selection
    assert not single.products and single.to_json()["selection_harmonic_products"] is False
    assert single.n_candidates == len(candidate_terms(order=2, products=False)) - 2
    assert not set(single.names) & set(product_harmonic_names(order=2))
    assert plan(run, "IA,IE").terms == "IA,IE" and plan(run, None).selection is None
    masked = plan(run, None, mask=f"{run.lines[0]},{run.lines[3]}").run
    assert masked.masked[[0, 3]].all() and masked.n_used == 78
    with pytest.raises(InputError, match="hold no observation"):
        plan(run, None, mask="1")


def test_flag_outliers_is_k_sigma_on_the_sky():
    r_a, r_e = np.array([0.1, 3.0, -0.2, 0.0]), np.array([0.0, 4.0, 0.1, 2.1])
    found = flag_outliers(r_a, r_e, 1.0, 2.0, lines=np.array([5, 6, 7, 8]))
    assert [f["line"] for f in found] == [6, 8] and found[0]["residual_arcsec"] == 5.0
    assert flag_outliers(r_a, r_e, 1.0, 2.0, masked=[False, True, False, False])[0]["index"] == 3


def test_mod_file_round_trip_with_fixed_terms(tmp_path):
    path = write_mod(tmp_path / "m.mod", ["IA", "HSCA5CE8"], [1209.2612, -0.5], [0.93, 0.12],
                     fixed={"IE": 0.0}, caption="MMT run", n_obs=80, rms_arcsec=0.9319,
                     order=["IA", "IE", "HSCA5CE8"])  # fmt: skip
    model = read_mod(path)
    assert model.names == ("IA", "IE", "HSCA5CE8") and model.fixed == (False, True, False)
    assert model.values == (1209.2612, 0.0, -0.5) and model.sigmas[::2] == (0.93, 0.12)
    assert (model.caption, model.n_obs, model.rms_arcsec) == ("MMT run", 80, 0.9319)
    text = path.read_text()
    assert text.splitlines()[1].split() == ["T", "80", "0.9319", "0.000", "0.0000"]
    assert text.rstrip().endswith("END") and "\n =IE " in text and "\n& HSCA5CE8" in text


def test_mod_reader_takes_tpoint_layouts_and_refuses_garbage(tmp_path):
    (tmp_path / "a.mod").write_text("Caption\n! comment\n  IA  12.5\n=IE -3 0\nEND\nignored\n")
    model = read_mod(tmp_path / "a.mod")
    assert model.names == ("IA", "IE") and np.isnan(model.sigmas[0]) and model.fixed[1]
    (tmp_path / "b.mod").write_text("Caption\n  IA  twelve\nEND\n")
    with pytest.raises(InputError, match="line 2"):
        read_mod(tmp_path / "b.mod")
    (tmp_path / "c.mod").write_text("Caption\nEND\n")
    with pytest.raises(InputError, match="no terms"):
        read_mod(tmp_path / "c.mod")


def test_trial_scores_of_a_step_equal_refitting_each_candidate(run):
    """The rank-one update scores every candidate as loo_rms/bic of the enlarged model do."""
    names = ["IA", "IE", "AW", "NPAE"]
    pool = ["AN", "TF", "HASA2", "HECE", "HSCA5CE8", "HESACE", "ECEC", "HESA7SE3"]
    matrix, target = design(run, names)
    extra, _ = design(run, pool)
    residual, q = _solve(matrix, target)
    for score, fn in (("loo", _brute_force_loo), ("bic", bic)):
        got, _ = _trial_scores(q, residual, extra, score)
        want = [fn(np.column_stack([matrix, extra[:, k]]), target) for k in range(len(pool))]
        np.testing.assert_allclose(got, want, rtol=1e-9, err_msg=score)


def test_the_stopping_rule_of_all_candidates_at_once_keeps_every_one_the_exact_rule_keeps(run):
    """The vectorised prefilter (rank-one errors, a slack), compiled and in numpy, never
    drops a candidate that the exact rule (a refit with it) passes, and here agrees."""
    names = ["IA", "IE"]
    pool = list(candidate_terms("altaz", 3, products=False)[2:])
    matrix, target = design(run, names)
    extra, _ = design(run, pool)
    old = _solve(matrix, target)
    for threshold in (0.0, 1.0, 2.5):
        thresholds = np.full(len(pool), threshold)
        values, fast = _trial_scores(old[1], old[0], extra, "loo", thresholds)
        plain_values, plain = _loo_trials(old[1], old[0], extra, thresholds)
        np.testing.assert_allclose(values, plain_values, rtol=1e-12)
        finite = np.isfinite(values)
        exact = [
            finite[k] and _gain_is_real(old, _solve(np.column_stack([matrix, extra[:, k]]),
                                                    target), threshold)
            for k in range(len(pool))
        ]  # fmt: skip
        assert np.all(fast[finite] >= np.asarray(exact)[finite])
        assert 0 < np.sum(exact) and np.sum(fast[finite]) == np.sum(exact) == np.sum(
            plain[finite])  # fmt: skip


def test_each_default_addition_passes_its_stopping_rule(run):
    """One paired SE for a standard term, the Bonferroni quantile over the harmonics for a
    harmonic (3.85 for 848), each checked by brute-force refits without each star."""
    from isp_jax.models.tpoint.harmonics import harmonic_term
    from isp_jax.selection.selection import harmonic_threshold

    chosen = select_terms(run)
    assert chosen.harmonic_threshold_se == pytest.approx(harmonic_threshold(848))
    assert 3.84 < chosen.harmonic_threshold_se < 3.86
    target = design(run, [])[1]
    names = list(chosen.base)
    for step in chosen.path[1:]:
        new = [*names, step["term"]] if step["action"] == "add" else [
            n for n in names if n != step["term"]]  # fmt: skip
        if step["action"] == "add":  # paired per-star LOO errors, refitted without each star
            diff = _brute_force_errors(design(run, names)[0], target) - _brute_force_errors(
                design(run, new)[0], target)  # fmt: skip
            k = chosen.harmonic_threshold_se if harmonic_term(step["term"]) else 1.0
            assert diff.mean() > k * diff.std(ddof=1) / np.sqrt(diff.size), step
        names = new
    assert tuple(names) == chosen.names
    # without the rule (any gain kept) the search goes on: more terms, a lower own LOO
    greedy = select_terms(run, threshold_se=0.0, harmonic_threshold_se=0.0, max_terms=53)
    assert len(greedy.names) > len(chosen.names) + 10
    assert greedy.loo_rms_arcsec < chosen.loo_rms_arcsec


def test_product_harmonics_are_tpoints_two_factor_names_without_duplicates():
    pairs = product_harmonic_names(order=8)
    assert len(pairs) == 3 * 2 * 8 * 2 * 8 - 2 * 8 and len(set(pairs)) == len(pairs)
    assert {"HESACE", "HSCA5CE8", "HSSA6CE6"} <= set(pairs) and "HSSACE" not in pairs
    assert len(candidate_terms()) == 12 + 96 + 752
    assert not set(product_harmonic_names(order=8)) & set(candidate_terms(products=False))
    x, y = np.array([0.3, 2.0]), np.array([0.5, 1.1])
    dx, _ = lookup("HSCA5CE8").basis(x, y)  # dA cos E = cos 5A cos 8E (A from North)
    np.testing.assert_allclose(np.asarray(dx) * np.cos(y), np.cos(5 * x) * np.cos(8 * y))
    equat = product_harmonic_names("equat", order=2)
    assert "HHSHCD2" in equat and "HXSHCD" not in equat and all(lookup(n, "equat") for n in equat)
