"""Many nights: the pooled model (shared + per-night terms) and leave-one-night-out
validation (``isp-jax validate``), on simulated nights and the four real MMT nights."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax.cli import main
from isp_jax.data import load_input
from isp_jax.io import PointingRun
from isp_jax.models.tpoint.terms import DEFAULT_TERMS, corrections
from isp_jax.selection.nights import carry, fit_pooled, validate_nights
from isp_jax.units import ARCSEC

DATA = Path(__file__).parent / "data"
MMT = sorted(DATA.glob("mmt_raw_*.dat"))
TRUTH = {"NPAE": -3.5, "CA": -6.0, "AN": 2.5, "AW": -10.3, "TF": 21.4, "TX": -2.7}


def _night(seed, n, ia, ie, noise=0.0, shared=TRUTH):
    """A simulated night: stars over the sky, raw = true - the model's correction + noise."""
    rng = np.random.default_rng(seed)
    az, el = rng.uniform(0, 2 * np.pi, n), np.deg2rad(rng.uniform(20, 85, n))
    values = {**shared, "IA": ia, "IE": ie}
    d_az, d_el = (np.asarray(d) for d in corrections(list(values.values()), list(values), az, el))
    n_az, n_el = rng.normal(0, noise, n), rng.normal(0, noise, n)
    raw_az = az - (d_az + n_az / np.cos(el)) * ARCSEC
    raw_el = el - (d_el + n_el) * ARCSEC
    return PointingRun(obs_az=az, obs_el=el, raw_az=raw_az, raw_el=raw_el,
                       masked=np.zeros(n, bool), lines=np.arange(1, n + 1))  # fmt: skip


def test_pooled_fit_recovers_shared_and_per_night_terms_of_noiseless_nights():
    offsets = [(1200.0, 3.0), (1195.0, 11.0), (1210.0, -4.0)]
    runs = [_night(k, 30, ia, ie) for k, (ia, ie) in enumerate(offsets)]
    pooled = fit_pooled(runs)
    assert pooled.per_night == ("IA", "IE") and set(pooled.shared) == set(TRUTH)
    np.testing.assert_allclose(pooled.shared_values, [TRUTH[n] for n in pooled.shared],
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(pooled.night_values, offsets, atol=1e-8)
    assert pooled.n_stars == (30, 30, 30) and pooled.sky_rms_arcsec < 1e-8


def test_carried_bands_cover_as_stated_when_the_model_holds():
    """Nights that differ only in IA, IE, 1" noise: over 60 held-out nights (the refreshed
    IA, IE are shared by a night's stars, so one night's fraction scatters), the 68/95 %
    bands cover 68/95 % of the residuals."""
    found = []
    for rep in range(60):
        train = [_night(100 * rep + k, 40, 1200.0 + 3 * k, 2.0 - k, noise=1.0) for k in range(3)]
        held = _night(100 * rep + 99, 60, 1190.0, 8.0, noise=1.0)
        found.append(carry(fit_pooled(train), held, refresh=6))
    assert found[0]["n_stars"] == 54
    inside_68, inside_95 = (np.mean([f[k] for f in found]) for k in ("inside_68", "inside_95"))
    assert abs(inside_68 - 0.683) < 0.03 and abs(inside_95 - 0.954) < 0.015
    rms = np.sqrt(np.mean([f["rms_arcsec"] ** 2 for f in found]))
    np.testing.assert_allclose(rms, np.sqrt(2.0), rtol=0.1)


def test_leave_one_night_out_on_the_four_mmt_nights():
    """Measured (refresh on 5 stars): the pooled model 8.98" mean RMS over the held-out
    nights, the single nights carried 10.54" on average; with each night's own noise from
    its refresh stars, their 95 % bands cover 80 % and 79 % of the held-out residuals (19 %
    for the single nights with their own fit's noise). The single night carried in the
    summary is the one an independent numpy leave-one-out over the training nights picks."""
    from isp_jax.selection.selection import design

    runs = [load_input(p, None, setup="altaz") for p in MMT]
    labels = [p.stem for p in MMT]
    rows = validate_nights(runs, refresh=5, labels=labels)
    assert len(rows) == 4 * 5  # three single nights, the chosen one and the pooled model
    pooled = [r for r in rows if r["model"] == "pooled"]
    single = [r for r in rows if r["model"].startswith("night ")]
    np.testing.assert_allclose(np.mean([r["rms_arcsec"] for r in pooled]), 8.979, atol=0.01)
    np.testing.assert_allclose(np.mean([r["rms_arcsec"] for r in single]), 10.544, atol=0.01)
    assert 0.7 < np.mean([r["inside_95"] for r in pooled]) < 0.9
    assert 0.7 < np.mean([r["inside_95"] for r in single]) < 0.9

    def own_fit(run):
        x, y = design(run, [*DEFAULT_TERMS])
        return np.linalg.lstsq(x, y, rcond=None)[0]

    def carried_rms(theta, run):  # IA, IE refitted on the first 5 stars, the rest held
        x, y = design(run, [*DEFAULT_TERMS])
        n = y.size // 2
        head = np.r_[np.arange(5), n + np.arange(5)]
        tail = np.setdiff1d(np.arange(2 * n), head)
        fixed = theta.copy()
        fixed[:2] = 0.0
        ia_ie = np.linalg.lstsq(x[head][:, :2], y[head] - x[head] @ fixed, rcond=None)[0]
        r = y[tail] - x[tail] @ np.r_[ia_ie, fixed[2:]]
        return np.sqrt(np.sum(r**2) / (r.size // 2))

    assert DEFAULT_TERMS[:2] == ("IA", "IE")
    thetas = [own_fit(r) for r in runs]
    for j, label in enumerate(labels):
        train = [i for i in range(4) if i != j]
        score = {i: np.mean([carried_rms(thetas[i], runs[k]) for k in train if k != i])
                 for i in train}  # fmt: skip
        chosen = next(r for r in rows if r["held_out"] == label and "chosen" in r)
        assert chosen["chosen"] == labels[min(score, key=score.get)]


def test_carried_bands_use_the_nights_own_noise_student_t():
    """A model fitted on 0.5" nights carried to a 3" night: the bands from the refresh
    stars' noise hold (over 40 simulated nights) where the model's own noise would give
    bands six times too narrow; with no carried covariance the band fraction is scipy's
    Student-t interval with 2K - 2 degrees of freedom."""
    from scipy.stats import t as student

    from isp_jax.selection.nights import band_fractions, night_noise

    found = []
    for rep in range(40):
        train = [_night(200 * rep + k, 40, 1200.0 + 3 * k, 2.0 - k, noise=0.5) for k in range(3)]
        held = _night(200 * rep + 99, 60, 1190.0, 8.0, noise=3.0)
        found.append(carry(fit_pooled(train), held, refresh=6))
    assert found[0]["noise_dof"] == 10 and found[0]["noise_from"] == "refresh stars"
    inside_68, inside_95 = (np.mean([f[k] for f in found]) for k in ("inside_68", "inside_95"))
    assert abs(inside_68 - 0.68) < 0.045 and abs(inside_95 - 0.95) < 0.025  # the bands' levels
    rng = np.random.default_rng(3)
    refresh, held = rng.normal(size=10) * 2.0, rng.normal(size=4000) * 2.0
    s2, lev = night_noise(refresh, 8), rng.uniform(0.0, 0.5, held.size)
    got = band_fractions(held, s2[:, None] * (1 + lev))
    z = np.abs(held) / np.sqrt(refresh @ refresh / 8 * (1 + lev))
    for key, level in (("inside_68", 0.68), ("inside_95", 0.95)):
        want = np.mean(z <= student.ppf(0.5 + level / 2, 8))
        assert got[key] == pytest.approx(want, abs=3e-3)  # 256 quantiles of the noise
    assert night_noise(refresh[:2], 0) is None


def test_summary_leaves_out_unconverged_chains_and_the_table_fits_long_labels():
    from isp_jax.selection.nights import summarise
    from isp_jax.workflows.validate import table

    long = "a_night_label_longer_than_twenty_four_characters"
    base = {"n_stars": 10, "rms_arcsec": 1.0, "inside_68": 0.5, "inside_95": 0.9}
    rows = [base | {"held_out": long, "model": "hierarchical", "converged": True},
            base | {"held_out": "b", "model": "hierarchical", "converged": False,
                    "rms_arcsec": 99.0},
            base | {"held_out": "b", "model": f"night {long}", "rms_arcsec": 3.0},
            base | {"held_out": "b", "model": "chosen single night", "chosen": long}]  # fmt: skip
    means = {m["model"]: m for m in summarise(rows)}
    assert means["hierarchical"]["rms_arcsec"] == 1.0
    assert means["hierarchical"]["excluded"] == ["b"] and means["hierarchical"]["n_nights"] == 1
    assert "best single night" not in means
    lines = table(rows).splitlines()
    assert len({len(line) for line in lines[:2]}) == 1  # columns aligned whatever the labels
    assert long in lines[1] and lines[2].endswith("(not converged)")


def test_validate_cli_writes_the_table_and_refuses_bad_input(tmp_path):
    out = tmp_path / "v.json"
    assert main(["validate", *map(str, MMT[:3]), "--refresh", "8", "--no-hierarchical", "--out",
                 str(out)]) == 0  # fmt: skip
    result = json.loads(out.read_text())
    assert result["refresh_stars"] == 8 and len(result["rows"]) == 3 * 4
    assert {m["model"] for m in result["summary"]} >= {"pooled", "chosen single night"}
    assert not any("best" in m["model"] for m in result["summary"])
    bad = tmp_path / "bad.json"
    assert main(["validate", str(MMT[0]), str(MMT[1]), "--refresh", "500", "--out",
                 str(bad)]) == 2  # fmt: skip
    assert main(["validate", str(MMT[0]), "--out", str(bad)]) == 2
    assert not bad.exists()


@pytest.mark.parametrize("terms", [None, ",".join(DEFAULT_TERMS)])
def test_one_night_pooled_is_its_own_fit(terms):
    from isp_jax.selection.selection import design

    run = load_input(MMT[0], None, setup="altaz")
    pooled = fit_pooled([run], terms)
    matrix, target = design(run, [*pooled.shared, *pooled.per_night])
    want = np.linalg.lstsq(matrix, target, rcond=None)[0]
    np.testing.assert_allclose(np.r_[pooled.shared_values, pooled.night_values[0]], want,
                               atol=1e-8)  # fmt: skip
