"""The pointing guide states the out-of-sample table of experiments/sky_model_table.py from
its JSON: every figure of the section is in the JSON, and the table holds every method."""

import importlib.util
import json
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TABLE = ROOT / "experiments" / "results" / "sky_model_table.json"
GUIDE = ROOT / "docs" / "guides" / "pointing-tpoint.md"
METHODS = ("standard", "stepwise", "fdr", "smooth", "auto")
EXTRA_TABLES = [ROOT / "experiments" / "results" / f"sky_model_{name}.json"
                for name in ("weight_rule", "carry_table", "integrated")]  # fmt: skip


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, float):
        yield obj


def _section() -> str:
    text = GUIDE.read_text(encoding="utf-8")
    start = text.index("### Models that predict held-out stars")
    return text[start : text.index("\n## ", start)]


def test_every_figure_of_the_guide_section_is_in_the_table():
    # the table, and the weight rules' and the carried models' tables beside it
    found = [json.loads(p.read_text()) for p in (TABLE, *EXTRA_TABLES)]
    known = {f"{x:.{d}f}" for x in _numbers(found) for d in (2, 3)}
    prose = _section().split("```", 2)[-1]  # after the code block that prints the table
    figures = re.findall(r"(\d+\.\d\d\d?)″", prose)  # two decimals, three where it says
    assert len(figures) >= 8
    assert set(figures) <= known, sorted(set(figures) - known)


def test_the_table_scores_every_method_on_every_run():
    table = json.loads(TABLE.read_text())
    assert {r["run"] for r in table["runs"]} >= {
        "auxtel_20200125",
        "auxtel_20200219",
        "auxtel_20200314",
        "auxtel_20220406",
    }
    for row in table["runs"]:
        for method in METHODS:
            cell = row["methods"][method]
            assert np.isfinite(cell["nested_loo_rms_arcsec"])
            assert np.isfinite(cell["leave_block_out_rms_arcsec"])
        # the goal on every run: auto within 10 % of the best method measured
        best = min(row["methods"][m]["nested_loo_rms_arcsec"] for m in METHODS)
        assert row["methods"]["auto"]["nested_loo_rms_arcsec"] <= 1.10 * best, row["run"]
        if row["n_stars"] < 20:  # the goal on small runs: never 5 % worse than the standard
            auto, standard = (
                row["methods"][m]["nested_loo_rms_arcsec"] for m in ("auto", "standard")
            )
            assert auto <= 1.05 * standard


def _table_script():
    spec = importlib.util.spec_from_file_location(
        "sky_model_table", ROOT / "experiments" / "sky_model_table.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_prior_refresh_loo_matches_brute_force_refits_without_each_star():
    # the table's refresh under the carried posterior (IA, IE free, the rest with the
    # model's covariance as prior, stars weighted by its noise), left out star by star
    from isp_jax.selection.selection import design

    script = _table_script()
    model = script._carried("auxtel_20200125", "standard")
    night = script._run("auxtel_20200219")
    names, cov = model["covariance"]
    constrained = [n for n in names if n not in ("IA", "IE")]
    free = ["IA", "IE", *constrained]
    matrix, target = design(night, free)
    mean = np.array([model["terms"][n] for n in constrained])
    precision = np.linalg.inv(cov[np.ix_(*[[names.index(n) for n in constrained]] * 2)])
    s2 = model["sigma"] ** 2
    n = target.size // 2
    errors = []
    for i in range(n):
        keep = np.ones(2 * n, bool)
        keep[[i, n + i]] = False
        a, y = matrix[keep], target[keep]
        # the MAP: (A^T A / s^2 + P) theta = A^T y / s^2 + P mu, P on the constrained terms
        lhs, rhs = a.T @ a / s2, a.T @ y / s2
        lhs[2:, 2:] += precision
        rhs[2:] += precision @ mean
        left = target[[i, n + i]] - matrix[[i, n + i]] @ np.linalg.solve(lhs, rhs)
        errors.append(left @ left)
    got = script._prior_refreshed_loo(model["terms"], model["covariance"], model["sigma"], night)
    np.testing.assert_allclose(got, np.sqrt(np.mean(errors)), rtol=1e-9)


def test_the_carry_tables_refolded_refreshes_match_the_tables_exact_ones():
    # the carry table refits every fold (rho in it); its harmonics-held folds must give the
    # sky-model table's exact LOO of the same refreshes, held and under the prior
    carry = json.loads(EXTRA_TABLES[1].read_text())["rows"]
    table = {(r["from"], r["to"]): r for r in json.loads(TABLE.read_text())["next_night"]}
    checked = 0
    for row in carry:
        exact = table[row["from"], row["to"]]
        for method in ("smooth", "auto"):
            cell = row[method]
            np.testing.assert_allclose(cell["held_loo_rms_arcsec"],
                                       exact["carried_refreshed_loo_rms_arcsec"][method],
                                       rtol=1e-9)  # fmt: skip
            if "default_held_loo_rms_arcsec" in cell:
                prior = exact["carried_prior_refreshed_loo_rms_arcsec"]
                np.testing.assert_allclose(
                    cell["default_held_loo_rms_arcsec"],
                    prior[f"{method}_given_harmonics"],
                    rtol=1e-9,
                )
                checked += 1
    assert checked >= 10


def test_the_persistence_prior_is_the_carry_tables_and_carries_auto_no_worse():
    # rho's prior in the code is the carry table's random-effects estimate (two decimals),
    # rederived here from the pairs' stars-alone rho with numpy (DerSimonian-Laird)
    from isp_jax.selection import persistence

    carry = json.loads(EXTRA_TABLES[1].read_text())
    prior = carry["persistence_prior"]
    cells = [r["auto"] for r in carry["rows"] if r["auto"].get("rho_night") is not None]
    rho = np.array([c["rho_night"] for c in cells])
    w = np.array([c["rho_night_se"] for c in cells]) ** -2
    fixed = np.sum(w * rho) / w.sum()
    q = np.sum(w * (rho - fixed) ** 2)
    tau2 = max(0.0, (q - (rho.size - 1)) / (w.sum() - np.sum(w**2) / w.sum()))
    w = 1 / (w**-1 + tau2)
    np.testing.assert_allclose([prior["mean"], prior["width"], prior["q"]],
                               [np.sum(w * rho) / w.sum(), np.sqrt(1 / w.sum() + tau2), q],
                               rtol=1e-9)  # fmt: skip
    assert (persistence.PRIOR_MEAN, persistence.PRIOR_WIDTH) == (
        round(prior["mean"], 2), round(prior["width"], 2))  # fmt: skip
    # carried and refreshed as fit --from does by default, auto at least as good as the
    # standard terms on every pair where it carries harmonics (the prior of all the pairs),
    # and within 0.5 % of them with the prior of the other pairs only
    for row in carry["rows"]:
        cell, standard = row["auto"], row["standard"]["default_loo_rms_arcsec"]
        if "default_scaled_loo_rms_arcsec" in cell:
            assert cell["default_scaled_loo_rms_arcsec"] <= standard, row["to"]
            assert cell["lopo_scaled_loo_rms_arcsec"] <= 1.005 * standard, row["to"]


def _carry_script(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "experiments"))  # it imports sky_model_table
    spec = importlib.util.spec_from_file_location(
        "sky_model_carry_table", ROOT / "experiments" / "sky_model_carry_table.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_drift_likelihood_is_scipys_and_its_maximum(monkeypatch):
    # the night's marginal likelihood of the carried covariance scaled by k (IA, IE flat;
    # the library's, isp_jax.pointing.prior_scale, that the experiment imports) on a real pair:
    # scipy's Gaussian density of the night's offsets projected off IA, IE (another
    # orthonormal basis, scipy's null space) at the found (k, s), and no nearby (k, s) higher
    from scipy.linalg import null_space
    from scipy.stats import multivariate_normal

    script = _carry_script(monkeypatch)
    table = _table_script()
    model = table._carried("auxtel_20200125", "standard")
    night = table._run("auxtel_20200219")
    matrix, target, _, mean, cov = script._prior_system(model["terms"], model["covariance"], night)
    found = script.drift_likelihood(matrix, target, mean, cov)

    def density(k, s):
        q = null_space(matrix[:, :2].T)
        z = q.T @ (target - matrix[:, 2:] @ mean)
        x = q.T @ matrix[:, 2:]
        return multivariate_normal(np.zeros(z.size), s**2 * np.eye(z.size) + k * x @ cov @ x.T
                                   ).logpdf(z)  # fmt: skip

    k, s = found["k"], found["s"]
    np.testing.assert_allclose(found["log_likelihood"], density(k, s), rtol=1e-9)
    for dk, ds in ((1.1, 1), (1 / 1.1, 1), (1, 1.02), (1, 1 / 1.02)):
        assert density(k * dk, s * ds) < density(k, s)


def test_group_persistence_recovers_each_groups_scale(monkeypatch):
    # a night whose elevation-only harmonics are half the carried ones and whose azimuth
    # harmonics are gone (no noise, IA and IE moved): rho = (0.5, 0) exactly
    from isp_jax.io.tpoint_file import PointingRun
    from isp_jax.models.tpoint.terms import corrections
    from isp_jax.units import ARCSEC

    script = _carry_script(monkeypatch)
    rng = np.random.default_rng(3)
    az, el = rng.uniform(0, 2 * np.pi, 30), rng.uniform(np.radians(20), np.radians(80), 30)
    carried = {"IA": 10.0, "IE": -5.0, "AN": 3.0, "HESE2": 4.0, "HECE3": -3.0, "HACA2": 5.0}
    truth = {"IA": 40.0, "IE": 7.0, "AN": 3.0, "HESE2": 2.0, "HECE3": -1.5, "HACA2": 0.0}
    d_x, d_y = corrections(np.array(list(truth.values())), list(truth), az, el)
    night = PointingRun(az, el, az - np.asarray(d_x) * ARCSEC, el - np.asarray(d_y) * ARCSEC,
                        np.zeros(30, bool))  # fmt: skip
    groups = script.group_persistence(carried, night)
    assert (groups["elevation_only"]["n"], groups["with_azimuth"]["n"]) == (2, 1)
    np.testing.assert_allclose([groups["elevation_only"]["rho"], groups["with_azimuth"]["rho"]],
                               [0.5, 0.0], atol=1e-8)  # fmt: skip


def test_the_few_star_refresh_is_the_map_of_those_stars(monkeypatch):
    # fit --from's default refresh of the standard terms on 6 of the night's stars, the
    # others predicted: numpy's MAP (IA, IE free, the rest under the carried covariance,
    # the stars weighted by the carried noise) on the same random sets
    from isp_jax.selection.selection import design

    script = _carry_script(monkeypatch)
    table = _table_script()
    model = table._carried("auxtel_20200125", "standard")
    night = table._run("auxtel_20200219")
    carried = {"standard": (model["terms"], model["covariance"], model["sigma"])}
    got = script.few_star_refresh(carried, night, sizes=(6,), draws=5, seed=1)["6"]
    names, cov = model["covariance"]
    matrix, target = design(night, names)  # IA, IE first
    precision = np.linalg.inv(np.asarray(cov)[2:, 2:])
    mean = np.array([model["terms"][n] for n in names[2:]])
    s2, n = model["sigma"] ** 2, target.size // 2
    errors, scored = 0.0, 0
    rng = np.random.default_rng(1 + 6)
    for _ in range(5):
        stars = rng.choice(n, 6, replace=False)
        rows = np.concatenate([stars, n + stars])
        out = np.setdiff1d(np.arange(2 * n), rows)
        a, y = matrix[rows], target[rows]
        lhs, rhs = a.T @ a / s2, a.T @ y / s2
        lhs[2:, 2:] += precision
        rhs[2:] += precision @ mean
        errors += np.sum((target[out] - matrix[out] @ np.linalg.solve(lhs, rhs)) ** 2)
        scored += n - 6
    np.testing.assert_allclose(got["standard_default"], np.sqrt(errors / scored), rtol=1e-8)


def test_the_carry_table_records_fdr_and_why_the_mod_carries():
    # the fdr rows and the .mod's diagnosis are on record, and agree with the sky-model
    # table's refreshes of the same models (computed there by its own loop)
    carry = json.loads(EXTRA_TABLES[1].read_text())["rows"]
    table = {(r["from"], r["to"]): r for r in json.loads(TABLE.read_text())["next_night"]}
    for row in carry:
        prior = table[row["from"], row["to"]]["carried_prior_refreshed_loo_rms_arcsec"]
        for method in ("standard", "fdr"):
            np.testing.assert_allclose(row[method]["default_loo_rms_arcsec"], prior[method],
                                       rtol=1e-9)  # fmt: skip
        if "tpoint_fauto_mod" in row:
            np.testing.assert_allclose(row["tpoint_fauto_mod"]["default_loo_rms_arcsec"],
                                       prior["tpoint_fauto_mod"], rtol=1e-9)  # fmt: skip
        assert set(row["few_stars"]) == {"6", "12"}


def test_the_integrated_refresh_carries_auto_no_worse_on_full_nights():
    # the default refresh (k and s averaged over their posterior): on every pair's full
    # second night auto carried is no worse than the standard terms refreshed the same way
    # (paired z below 2), nor than its own model refresh beyond 1 %; and the simulated pairs
    # without drift cost it under 2 % on average on full nights and few stars
    found = json.loads(EXTRA_TABLES[2].read_text())
    assert len(found["pairs"]) == 6
    for row in found["pairs"]:
        paired = row["full"]["paired"]
        assert paired["auto_against_standard"]["z"] < 2, row["from"]
        assert paired["auto_against_model_refresh"]["ratio"] < 1.01, row["from"]
    still = next(r for r in found["simulated"] if r["drift_arcsec"] == 0)
    assert max(still[case]["mean"] for case in ("full", "6", "12")) < 1.02
