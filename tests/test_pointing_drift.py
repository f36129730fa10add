"""Drift terms ``NAME:COVARIATE`` (isp_jax.models.tpoint.drift): a term's coefficient varying
linearly with a per-star covariate, read from the files that carry one (the MMT logs' LST:,
the sidereal time of an EQUAT run)."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import isp_jax as ij
from isp_jax.cli import main
from isp_jax.errors import InputError
from isp_jax.io import read_tpoint
from isp_jax.io.mmt_log import read_mmt_log
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.drift import SIDEREAL_PER_SOLAR, hours_from_sidereal
from isp_jax.models.tpoint.terms import corrections, parse_terms
from isp_jax.selection.nights import fit_pooled
from isp_jax.selection.selection import design
from isp_jax.units import ARCSEC

DATA = Path(__file__).parent / "data"
MMT = sorted(DATA.glob("mmt_raw_*.dat"))
STANDARD = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
TRUTH = {"IA": 30.0, "IE": -12.0, "NPAE": 4.0, "CA": -6.0, "AN": 2.5, "AW": -10.0, "TF": 15.0,
         "TX": -2.0}  # fmt: skip
DRIFT = {"IA:TIME": 6.0, "IE:TIME": -4.0}  # arcsec per hour


def _simulated_run(n=120, noise_arcsec=1.0, seed=3) -> PointingRun:
    """A run over 4 h whose IA and IE drift linearly in time (the centred-time model)."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(0, 2 * np.pi, n)
    el = np.deg2rad(rng.uniform(20, 85, n))
    hours = np.sort(rng.uniform(0, 4, n))
    dt = hours - hours.mean()
    d_a, d_e = corrections(np.array(list(TRUTH.values())), list(TRUTH), az, el)
    d_a = np.asarray(d_a) + DRIFT["IA:TIME"] * dt  # IA's basis is (1, 0)
    d_e = np.asarray(d_e) + DRIFT["IE:TIME"] * dt  # IE's is (0, 1)
    d_a = d_a + rng.normal(0, noise_arcsec, n) / np.cos(el)  # the noise on the sky
    d_e = d_e + rng.normal(0, noise_arcsec, n)
    return PointingRun(obs_az=az, obs_el=el, raw_az=az - d_a * ARCSEC, raw_el=el - d_e * ARCSEC,
                       masked=np.zeros(n, bool), site={"latitude_deg": 31.7},
                       lines=np.arange(n) + 4, covariates={"time": hours})  # fmt: skip


def test_a_simulated_drift_is_recovered_within_its_standard_error():
    run = _simulated_run()
    names = [*STANDARD, *DRIFT]
    result = ij.fit(ij.build_problem(run, model="tpoint", free=names))
    assert result.names == tuple(names)
    assert result.problem.units[-2:] == ("arcsec/hour", "arcsec/hour")
    truth = {**TRUTH, **DRIFT}
    for name, value, err in zip(result.names, result.value, result.stderr, strict=True):
        assert abs(value - truth[name]) < 3 * err, (name, value, err)
    # the standard errors are a real measure: a rate of 6"/h on 120 stars over 4 h
    assert 0.1 < result.stderr[-2] < 1.0
    # the same numbers as the linear design (selection.design) solved by numpy
    matrix, target = design(run, names)
    np.testing.assert_allclose(result.value, np.linalg.lstsq(matrix, target, rcond=None)[0],
                               atol=1e-6)  # fmt: skip


def test_the_design_column_is_the_term_times_the_centred_covariate():
    run = _simulated_run(n=20)
    dt = run.covariates["time"] - run.covariates["time"].mean()
    matrix, _ = design(run, ["IA:time", "IE:TIME", "AN:time"])
    n, el, az = run.n_obs, run.obs_el, run.obs_az
    np.testing.assert_allclose(matrix[:n, 0], np.cos(el) * dt, atol=1e-15)
    np.testing.assert_allclose(matrix[n:, 0], 0.0)
    np.testing.assert_allclose(matrix[n:, 1], dt, atol=1e-15)
    an = design(run, ["AN"])[0][:, 0]
    np.testing.assert_allclose(matrix[:, 2], an * np.tile(dt, 2), atol=1e-14)
    np.testing.assert_allclose(matrix[n:, 2], np.cos(az) * dt, atol=1e-14)  # dE = AN cos A
    # masking stars leaves the centre (the run's mean) where it was
    masked = dataclasses.replace(run, masked=np.arange(n) < 5)
    np.testing.assert_allclose(design(masked, ["IA:time"])[0][:, 0],
                               matrix[np.r_[5:n, n + 5 : 2 * n], 0])  # fmt: skip


def test_sidereal_time_is_unwrapped_at_24_hours_and_turned_into_solar_hours():
    hours = hours_from_sidereal([23.5, 23.9, 0.2, 0.5, 1.0])
    np.testing.assert_allclose(hours * SIDEREAL_PER_SOLAR, [0.0, 0.4, 0.7, 1.0, 1.5], atol=1e-12)


def test_mmt_logs_carry_the_time_of_each_star_from_its_lst():
    text = (DATA / "mmt_raw_20210821.dat").read_text().splitlines()
    lst = [line.split()[1] for line in text if line.startswith("LST:")]
    h, m, s = (float(x) for x in lst[1].split(":"))
    h0, m0, s0 = (float(x) for x in lst[0].split(":"))
    for path in MMT:
        run = read_mmt_log(path)
        t = run.covariates["time"]
        assert t.shape == (run.n_obs,) and t[0] == 0.0
        assert np.all(np.diff(t) >= 0) and 0.5 < t[-1] < 12.0  # stars in time order, one night
    first = read_mmt_log(MMT[0]).covariates["time"]
    seconds = (h - h0) * 3600 + (m - m0) * 60 + (s - s0)
    assert first[1] == pytest.approx(seconds / 3600 / SIDEREAL_PER_SOLAR, abs=1e-12)


def test_equatorial_runs_carry_the_time_of_their_sidereal_column(tmp_path):
    path = tmp_path / "equat.dat"
    path.write_text(
        "Equatorial run\n: EQUAT\n+31 41 19.6 2024 3 1\n"
        "10 00 00.0 +20 00 00.0 10 00 01.0 +20 00 02.0 23 30.0\n"
        "11 00 00.0 +30 00 00.0 11 00 01.0 +30 00 02.0 23 54.0\n"
        "12 00 00.0 +40 00 00.0 12 00 01.0 +40 00 02.0 00 30.0\nEND\n"
    )
    t = read_tpoint(path).covariates["time"]
    np.testing.assert_allclose(t * SIDEREAL_PER_SOLAR, [0.0, 0.4, 1.0], atol=1e-12)


def test_a_run_without_the_covariate_and_an_unknown_covariate_are_refused():
    dat = read_tpoint(DATA / "mmt_k_and_e_20210821.dat")  # an ALTAZ file: no time per star
    assert "time" not in dat.covariates
    given = r"\(its covariates: temperature, pressure\)"
    with pytest.raises(InputError, match=r"IA:time: the run .* gives no per-star time " + given):
        design(dat, ["IA", "IA:time"])
    with pytest.raises(InputError, match="no per-star time"):
        ij.build_problem(dat, model="tpoint", free=["IA", "IE", "IA:time"])
    with pytest.raises(InputError, match="unknown TPOINT term"):
        parse_terms("IA,IA:humidity")
    still = dataclasses.replace(dat, covariates={"time": np.full(dat.n_obs, 2.0)})
    with pytest.raises(InputError, match="does not vary over the run"):
        design(still, ["IA:time"])


def test_many_nights_share_a_drift_rate():
    runs = [read_mmt_log(p) for p in MMT[:2]]
    pooled = fit_pooled(runs, [*STANDARD, "IA:time"])
    assert "IA:TIME" in pooled.shared
    # the pooled design, written out here: each night's columns stacked, IA, IE per night
    blocks = [design(r, [n for n in STANDARD if n not in ("IA", "IE")] + ["IA:time"]) for r in runs]
    per_night = [design(r, ["IA", "IE"])[0] for r in runs]
    rows = [np.hstack([b[0], *(p if k == j else np.zeros((b[0].shape[0], 2))
                               for k, p in enumerate(per_night))])
            for j, b in enumerate(blocks)]  # fmt: skip
    theta = np.linalg.lstsq(np.vstack(rows), np.concatenate([b[1] for b in blocks]), rcond=None)[0]
    np.testing.assert_allclose(pooled.shared_values, theta[: len(pooled.shared)], atol=1e-8)


def test_cli_fit_writes_the_rates_and_no_tpoint_model_file(tmp_path, capsys):
    out = tmp_path / "fit"
    terms = ",".join([*STANDARD, "IA:time", "IE:time"])
    assert main(["fit", str(MMT[0]), "--terms", terms, "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "fit.json").read_text())
    rates = result["parameters"]
    assert rates["IA:TIME"]["unit"] == rates["IE:TIME"]["unit"] == "arcsec/hour"
    assert not (out / "model.mod").exists() and result["model_file"] == "model.json"
    model = ij.load_model(out / "model.json")
    assert model.names[-2:] == ("IA:TIME", "IE:TIME")
    # applied to another night: evaluated with that night's times
    assert main(["apply", str(out / "model.json"), str(MMT[1]), "--out",
                 str(tmp_path / "applied"), "--quiet"]) in (0, 3)  # fmt: skip
    # a file without per-star times: exit 2, one line, nothing written
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["fit", str(DATA / "mmt_k_and_e_20210821.dat"), "--terms", terms, "--out",
                 str(bad)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no per-star time" in err[0] and not bad.exists()


def test_held_drift_terms_refresh_like_any_other_term(tmp_path):
    """Held at the full fit's values, the drift terms leave IA, IE where the full fit put
    them; ``--from MODEL --refit IA,IE --refit-prior none`` holds a model's drift terms (no
    model.mod)."""
    run = read_mmt_log(MMT[2])
    names = [*STANDARD, "IA:time", "IE:time"]
    full = ij.fit(ij.build_problem(run, model="tpoint", free=names))
    values = dict(zip(full.names, map(float, full.value), strict=True))
    held = {k: v for k, v in values.items() if k not in ("IA", "IE")}
    refreshed = ij.fit(ij.build_problem(run, model="tpoint", free=["IA", "IE"], fixed=held))
    np.testing.assert_allclose(refreshed.value, [values["IA"], values["IE"]], atol=1e-6)
    out = tmp_path / "fit"
    assert main(["fit", str(MMT[2]), "--terms", ",".join(names), "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    again = tmp_path / "again"
    assert main(["fit", str(MMT[2]), "--from", str(out / "model.json"), "--refit", "IA,IE",
                 "--refit-prior", "none", "--out", str(again), "--quiet"]) == 0  # fmt: skip
    result = json.loads((again / "fit.json").read_text())["parameters"]
    assert result["IA:TIME"]["free"] is False and not (again / "model.mod").exists()
    assert result["IA"]["value"] == pytest.approx(values["IA"], abs=1e-5)


def _night(temperature, ia, ie, seed, n=60, tf_rate=0.8, mean_temperature=9.0):
    """A simulated night at one temperature: TF = 15 + tf_rate (T - mean_temperature)."""
    rng = np.random.default_rng(seed)
    az, el = rng.uniform(0, 2 * np.pi, n), np.deg2rad(rng.uniform(20, 85, n))
    truth = {**TRUTH, "IA": ia, "IE": ie, "TF": 15.0 + tf_rate * (temperature - mean_temperature)}
    d_a, d_e = (np.asarray(d) for d in corrections(np.array(list(truth.values())), list(truth),
                                                   az, el))  # fmt: skip
    d_a = d_a + rng.normal(0, 1.0, n) / np.cos(el)
    d_e = d_e + rng.normal(0, 1.0, n)
    return PointingRun(obs_az=az, obs_el=el, raw_az=az - d_a * ARCSEC, raw_el=el - d_e * ARCSEC,
                       masked=np.zeros(n, bool), site={"latitude_deg": 31.7},
                       covariates={"temperature": np.full(n, float(temperature))})  # fmt: skip


def test_a_per_night_temperature_drives_a_shared_drift_over_several_nights():
    temperatures = (2.0, 8.0, 13.0, 18.0, 4.0)  # mean 9.0, equal star counts
    runs = [_night(t, 20.0 + 3 * k, -5.0 - k, seed=10 + k) for k, t in enumerate(temperatures)]
    pooled = fit_pooled(runs, [*STANDARD, "TF:temperature"])
    assert pooled.centres == {"temperature": pytest.approx(9.0)}
    k = pooled.shared.index("TF:TEMPERATURE")
    err = np.sqrt(np.diag(pooled.covariance))
    assert abs(pooled.shared_values[k] - 0.8) < 3 * err[k] and err[k] < 0.2
    tf = pooled.shared.index("TF")  # TF at the nights' mean temperature
    assert abs(pooled.shared_values[tf] - 15.0) < 3 * err[tf]
    # one night, or nights of one temperature: not determined, said so
    with pytest.raises(InputError, match="does not vary between the nights"):
        fit_pooled(runs[:1], [*STANDARD, "TF:temperature"])
    with pytest.raises(InputError, match="one value per run"):
        design(runs[0], ["TF:temperature"])


def test_the_site_record_gives_the_temperature_and_pressure_of_every_star(tmp_path):
    run = read_tpoint(DATA / "mmt_k_and_e_20210821.dat")  # site: 13.0 C, 741 mbar
    assert np.all(run.covariates["temperature"] == 13.0) and run.covariates["pressure"].shape == (
        run.n_obs,)  # fmt: skip
    assert np.all(run.covariates["pressure"] == 741.0)
    out = tmp_path / "one"
    terms = ",".join([*STANDARD, "TF:temperature"])
    assert main(["fit", str(DATA / "mmt_k_and_e_20210821.dat"), "--terms", terms, "--out",
                 str(out)]) == 2 and not out.exists()  # fmt: skip


def test_at_bare_positions_a_model_is_taken_at_its_mean_covariate(tmp_path):
    """predict of poses (no star, no time): the drift terms add nothing, whatever their rate;
    model.json names their unit."""
    out = tmp_path / "fit"
    terms = ",".join([*STANDARD, "IA:time", "IE:time"])
    assert main(["fit", str(MMT[2]), "--terms", terms, "--out", str(out), "--quiet"]) == 0
    saved = json.loads((out / "model.json").read_text())
    assert saved["terms"]["IA:TIME"]["unit"] == "arcsec/hour"
    assert saved["terms"]["IA"]["unit"] == "arcsec"
    saved["terms"]["IA:TIME"]["value"] = saved["terms"]["IE:TIME"]["value"] = 1000.0
    (tmp_path / "steep.json").write_text(json.dumps(saved))
    poses = {"az": np.deg2rad([30.0, 120.0, 250.0]), "el": np.deg2rad([25.0, 50.0, 80.0])}
    one = ij.load_model(out / "model.json").predict(poses)
    other = ij.load_model(tmp_path / "steep.json").predict(poses)
    np.testing.assert_allclose(other.error_az, one.error_az, atol=1e-9)
    np.testing.assert_allclose(other.error_el, one.error_el, atol=1e-9)
    assert np.all(np.abs(one.error_az) > 100)  # IA is there: the prediction is not empty


def test_the_kinematic_model_refuses_drift_terms():
    run = read_mmt_log(MMT[2])
    chain = ij.build_problem(run, model="kinematic").names
    with pytest.raises(InputError, match=r"unknown terms \['TF:time'\]"):
        ij.build_problem(run, model="kinematic", free=[*chain, "TF:time"])


def test_an_mmt_log_without_every_lst_has_no_time_and_a_bad_lst_names_its_line(tmp_path):
    lines = (DATA / "mmt_raw_20210821.dat").read_text().splitlines()
    first_lst = next(k for k, line in enumerate(lines) if line.startswith("LST:"))
    partial = tmp_path / "partial.dat"
    partial.write_text("\n".join(lines[:first_lst] + lines[first_lst + 1 :]) + "\n")
    assert "time" not in read_mmt_log(partial).covariates
    bad = tmp_path / "bad.dat"
    bad.write_text("\n".join([*lines[:first_lst], "LST: 25:00:00", *lines[first_lst + 1 :]]))
    with pytest.raises(InputError, match="sidereal time") as caught:
        read_mmt_log(bad)
    assert f"{first_lst + 1}" in str(caught.value)
