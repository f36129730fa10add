"""The exact kinematic model of an equatorial mount, its TPOINT names, and EQUAT runs.

Checked against an independent implementation written here with scipy's
Rotation: the mount is composed in the site's local frame (East, North, Up)
at the run's latitude, each axis tilt as the explicit product ``T R T^-1``,
and the pointing turned into (H, D) by the spherical triangle.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from isp_jax import build_problem, fit
from isp_jax.cli import main
from isp_jax.errors import InputError
from isp_jax.io import read_tpoint
from isp_jax.kinds.mounts.equat import (
    DEFAULT_FREE,
    TPOINT_FROM_CHAIN,
    from_tpoint,
    polar_axis_offsets,
    to_tpoint,
)
from isp_jax.models.chain import error_names, readout
from isp_jax.models.tpoint import corrections
from isp_jax.pointing import equat_kinematic_problem, tpoint_problem
from isp_jax.units import ARCSEC

CHAIN_NAMES = error_names("equat")
LATITUDE_DEG = 31.7


# ---------------------------------------------------------------- the independent model


def _equatorial_frame(phi):
    """Columns: West, meridian point of the equator, celestial pole, in (East, North, Up)."""
    return np.array(
        [[-1.0, 0.0, 0.0], [0.0, -np.sin(phi), np.cos(phi)], [0.0, np.cos(phi), np.sin(phi)]]
    ).T


def _hadec_of_enu(v, phi):
    """(H West+, D) of unit vectors v (East, North, Up) at latitude phi (spherical triangle)."""
    a = np.arctan2(v[:, 0], v[:, 1])  # azimuth from North through East
    e = np.arcsin(np.clip(v[:, 2], -1, 1))
    d = np.arcsin(np.sin(phi) * np.sin(e) + np.cos(phi) * np.cos(e) * np.cos(a))
    h = np.arctan2(
        -np.cos(e) * np.sin(a), np.sin(e) * np.cos(phi) - np.cos(e) * np.cos(a) * np.sin(phi)
    )
    return h, d


def _scipy_pointing(errors_rad, raw_h, raw_d, phi, base=None):
    """True (H, D) of a mount at raw (H', D'), composed in the local frame with scipy.

    ``base``: an extra rigid rotation of the whole mount in the local frame (scipy
    Rotation), e.g. a misplaced polar axis.
    """
    g = {n: errors_rad.get(n, 0.0) for n in CHAIN_NAMES}
    frame = Rotation.from_matrix(_equatorial_frame(phi))
    t_ha = Rotation.from_rotvec([g["ha_tilt_x"], g["ha_tilt_y"], 0.0])
    t_dec = Rotation.from_rotvec([0.0, g["dec_tilt_y"], g["dec_tilt_z"]])
    collim = Rotation.from_rotvec([g["los_collim_x"], 0.0, g["los_collim_z"]])
    out = []
    for h, d in zip(raw_h, raw_d, strict=True):
        r_ha = t_ha * Rotation.from_euler("z", -h + g["ha_zero"]) * t_ha.inv()
        r_dec = t_dec * Rotation.from_euler("x", d + g["dec_zero"]) * t_dec.inv()
        mount = frame if base is None else base * frame
        out.append((mount * r_ha * r_dec * collim).apply([0.0, 1.0, 0.0]))
    return _hadec_of_enu(np.array(out), phi)


# ---------------------------------------------------------------- simulated runs


def _sexa(x_deg, hours=False):
    v = x_deg / 15.0 if hours else x_deg
    sign = "-" if v < 0 else ("" if hours else "+")
    v = abs(v)
    d, m = int(v), int((v - int(v)) * 60)
    return f"{sign}{d:02d} {m:02d} {((v - d) * 60 - m) * 60:09.6f}"


def _write_run(path, obs_h, obs_d, raw_h, raw_d, rng, latitude_deg=LATITUDE_DEG):
    """A TPOINT ': EQUAT' file of the given true and raw (H, D), with random sidereal times."""
    st = rng.uniform(0, 360, len(obs_h))
    lat = abs(latitude_deg)
    sign = "-" if latitude_deg < 0 else "+"
    site = f"{sign}{int(lat):02d} {int(lat * 60) % 60:02d} {(lat * 3600) % 60:05.2f} 2024 3 1"
    lines = ["Simulated equatorial run", ": EQUAT", site]
    for k in range(len(obs_h)):
        ra, raw_ra = (np.mod(st[k] - np.rad2deg(x[k]), 360) for x in (obs_h, raw_h))
        st_h = st[k] / 15.0
        lines.append(
            f"{_sexa(ra, True)} {_sexa(np.rad2deg(obs_d[k]))} {_sexa(raw_ra, True)}"
            f" {_sexa(np.rad2deg(raw_d[k]))} {int(st_h):02d} {(st_h - int(st_h)) * 60:.8f}"
        )
    path.write_text("\n".join([*lines, "END"]) + "\n")
    return path


TRUTH = {"ha_zero": 45.0, "dec_zero": -30.0, "los_collim_z": 20.0, "dec_tilt_y": 12.0,
         "ha_tilt_x": -25.0, "ha_tilt_y": 35.0}  # fmt: skip
TF_TRUTH = 8.0


def _simulated_run(path, rng, n=80, noise=0.5):
    """Stars at random raw (H', D') pointed by the scipy mount (TRUTH + TF) plus noise."""
    phi = np.deg2rad(LATITUDE_DEG)
    raw_h, raw_d = rng.uniform(-1.4, 1.4, n), rng.uniform(-0.5, 1.2, n)
    h, d = _scipy_pointing({k: v * ARCSEC for k, v in TRUTH.items()}, raw_h, raw_d, phi)
    h0, d0 = h, d
    for _ in range(3):  # TF at the true position, as the model evaluates it
        dh, dd = corrections(jnp.array([TF_TRUTH]), ("TF",), h, d, mount="equat",
                             latitude_rad=phi)  # fmt: skip
        h, d = h0 + np.asarray(dh) * ARCSEC, d0 + np.asarray(dd) * ARCSEC
    h = h + rng.normal(0, noise, n) * ARCSEC / np.cos(d)
    d = d + rng.normal(0, noise, n) * ARCSEC
    return read_tpoint(_write_run(path, h, d, raw_h, raw_d, rng))


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    rng = np.random.default_rng(20240301)
    return _simulated_run(tmp_path_factory.mktemp("equat") / "sim.dat", rng)


# ---------------------------------------------------------------- mapping and readouts


def test_readout_equals_the_independent_scipy_mount(rng):
    phi = np.deg2rad(-29.3)
    h, d = rng.uniform(-3.0, 3.0, 40), rng.uniform(-1.4, 1.4, 40)
    errors = dict(zip(CHAIN_NAMES, rng.normal(0, 200.0, len(CHAIN_NAMES)) * ARCSEC, strict=True))
    want_h, want_d = _scipy_pointing(errors, h, d, phi)
    got_h, got_d = readout("equat", errors, {"ha": jnp.asarray(h), "dec": jnp.asarray(d)})
    dh = np.mod(np.asarray(got_h) - want_h + np.pi, 2 * np.pi) - np.pi
    np.testing.assert_allclose(dh * np.cos(d) / ARCSEC, 0.0, atol=1e-6)
    np.testing.assert_allclose((np.asarray(got_d) - want_d) / ARCSEC, 0.0, atol=1e-6)
    ideal_h, ideal_d = readout("equat", {}, {"ha": jnp.asarray(h), "dec": jnp.asarray(d)})
    np.testing.assert_allclose(np.asarray(ideal_d), d, atol=1e-14)
    np.testing.assert_allclose(np.mod(np.asarray(ideal_h) - h + np.pi, 2 * np.pi) - np.pi, 0,
                               atol=1e-14)  # fmt: skip


@jax.jit
def _exact(values_arcsec, h, d):
    errors = {n: values_arcsec[k] * ARCSEC for k, n in enumerate(CHAIN_NAMES)}
    return readout("equat", errors, {"ha": h, "dec": d})


def test_chain_terms_map_exactly_onto_tpoint_terms_at_first_order(rng):
    h, d = jnp.asarray(rng.uniform(-3, 3, 60)), jnp.asarray(rng.uniform(-1.2, 1.3, 60))
    steps = jnp.concatenate([jnp.eye(8), -jnp.eye(8)])
    a, e = jax.vmap(_exact, in_axes=(0, None, None))(steps, h, d)
    wrap = lambda x: (x + jnp.pi) % (2 * jnp.pi) - jnp.pi  # noqa: E731
    sky = jnp.concatenate([wrap(a - h) / ARCSEC * jnp.cos(d), (e - d) / ARCSEC], axis=-1)
    design = np.asarray(sky[:8] - sky[8:]).T / 2.0
    for k, name in enumerate(CHAIN_NAMES):
        values = {t: row.get(name, 0.0) for t, row in TPOINT_FROM_CHAIN.items()}
        dh, dd = corrections(jnp.array(list(values.values())), tuple(values), h, d,
                             mount="equat", latitude_rad=0.55)  # fmt: skip
        want = np.concatenate([np.asarray(dh) * np.cos(d), np.asarray(dd)])
        np.testing.assert_allclose(design[:, k], want, atol=1e-8, err_msg=name)


def test_from_tpoint_inverts_to_tpoint():
    values = {"IH": 300.0, "ID": -12.0, "CH": 7.0, "NP": -3.5, "MA": 41.0, "ME": -18.0, "TF": 5.0}
    back = to_tpoint(from_tpoint(values))
    for name, value in values.items():
        assert back[name] == pytest.approx(value, abs=1e-12)


@pytest.mark.parametrize("latitude_deg", [31.7, -29.3, 60.0])
def test_a_misplaced_polar_axis_is_ma_and_me_through_the_latitude(latitude_deg, rng):
    """A mount whose pole sits at azimuth dA (East +), elevation phi + dE in the site's frame.

    A rigid turn about the local vertical and the East axis (no chain term): the
    linear TPOINT fit must find MA = dA cos phi, ME = -dE, IH = -dA sin phi, and
    :func:`polar_axis_offsets` must give (dA, dE) back.
    """
    phi = np.deg2rad(latitude_deg)
    d_az, d_el = 120.0, -45.0  # arcsec
    base = Rotation.from_euler("z", -d_az * ARCSEC) * Rotation.from_euler("x", d_el * ARCSEC)
    raw_h, raw_d = rng.uniform(-1.4, 1.4, 60), rng.uniform(-0.8, 1.2, 60)
    h, d = _scipy_pointing({}, raw_h, raw_d, phi, base=base)
    seen_h = (np.mod(h - raw_h + np.pi, 2 * np.pi) - np.pi) / ARCSEC
    names = ("IH", "ID", "MA", "ME")
    basis = [corrections(jnp.eye(4)[k], names, h, d, mount="equat", latitude_rad=phi)
             for k in range(4)]  # fmt: skip
    matrix = np.stack([np.concatenate([np.asarray(bh) * np.cos(d), np.asarray(bd)])
                       for bh, bd in basis], axis=1)  # fmt: skip
    target = np.concatenate([seen_h * np.cos(d), (d - raw_d) / ARCSEC])
    value = dict(zip(names, np.linalg.lstsq(matrix, target, rcond=None)[0], strict=True))
    # second order: (120" in rad) x 120" ~ 0.07"
    assert value["MA"] == pytest.approx(d_az * np.cos(phi), abs=0.1)
    assert value["ME"] == pytest.approx(-d_el, abs=0.1)
    assert value["IH"] == pytest.approx(-d_az * np.sin(phi), abs=0.1)
    assert value["ID"] == pytest.approx(0.0, abs=0.1)
    back = polar_axis_offsets(value["MA"], value["ME"], phi)
    np.testing.assert_allclose(back, (d_az, d_el), atol=0.2)


def test_problem_checks_its_run_and_free_set(sim_run, tmp_path):
    assert equat_kinematic_problem(sim_run).names == DEFAULT_FREE
    assert build_problem(sim_run, model="kinematic").info.setup == "equat"
    with pytest.raises(InputError, match="unknown terms"):
        equat_kinematic_problem(sim_run, ["ha_zero", "IH"])
    altaz = tmp_path / "altaz.dat"
    altaz.write_text("t\n: ALTAZ\n+31 41 19.6\n10 40 10.01 40.01\n100 50 100.02 50\n")
    with pytest.raises(InputError, match="EQUAT"):
        equat_kinematic_problem(read_tpoint(altaz))


# ---------------------------------------------------------------- fits of simulated runs


@pytest.mark.slow
def test_kinematic_and_linear_fits_agree_and_recover_the_truth(sim_run):
    kinematic = fit(equat_kinematic_problem(sim_run, (*DEFAULT_FREE, "TF")))
    linear = fit(tpoint_problem(sim_run, "IH,ID,CH,NP,MA,ME,TF"))
    assert kinematic.converged and linear.converged
    k_val = dict(zip(kinematic.names, np.asarray(kinematic.value), strict=True))
    k_sig = dict(zip(kinematic.names, np.asarray(kinematic.stderr), strict=True))
    l_val = dict(zip(linear.names, np.asarray(linear.value), strict=True))
    l_sig = dict(zip(linear.names, np.asarray(linear.stderr), strict=True))
    # (b) the kinematic fit recovers the simulated chain terms and TF
    for name, value in {**TRUTH, "TF": TF_TRUTH}.items():
        assert abs(k_val[name] - value) < 4 * k_sig[name], name
    # (a) mapped to TPOINT names, it agrees with the linear fit to well under a sigma
    mapped = to_tpoint(k_val)
    truth = to_tpoint({**TRUTH, "TF": TF_TRUTH})
    for name in linear.names:
        assert abs(mapped[name] - l_val[name]) < 0.1 * l_sig[name], (name, mapped, l_val)
        # (b) and the linear fit recovers the truth under TPOINT names
        assert abs(l_val[name] - truth[name]) < 4 * l_sig[name], name
    assert max(l_sig.values()) < 1.0


@pytest.mark.slow
def test_cli_fits_an_equat_run_with_the_kinematic_model(sim_run, tmp_path):
    out = tmp_path / "out"
    free = ",".join((*DEFAULT_FREE, "TF"))
    code = main(["fit", sim_run.source, "--model", "kinematic", "--free", free, "--out", str(out)])
    assert code == 0
    result = json.loads((out / "fit.json").read_text())
    assert result["setup"] == "equat" and list(result["parameters"]) == free.split(",")
    for name, value in {**TRUTH, "TF": TF_TRUTH}.items():
        got = result["parameters"][name]
        assert abs(got["value"] - value) < 4 * got["stderr"], name
    report = (out / "report.md").read_text()
    assert "kinematic model mapped to TPOINT names" in report and "| MA |" in report
