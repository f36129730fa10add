"""katpoint's PointingModel (isp_jax.io.katpoint) against katpoint itself: its offsets, its
files and its own fit of a real run (the MMT run of 2021-08-21)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isp_jax.errors import InputError
from isp_jax.io.katpoint import (
    TERMS,
    format_katpoint,
    katpoint_to_tpoint,
    read_katpoint,
    tpoint_to_katpoint,
    write_katpoint,
)
from isp_jax.models.tpoint.terms import corrections
from isp_jax.units import ARCSEC_PER_RAD

katpoint = pytest.importorskip("katpoint")
pytestmark = pytest.mark.filterwarnings("ignore::FutureWarning", "ignore::DeprecationWarning")

MMT_RUN = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"
MAPPED = (1, 3, 4, 5, 6, 7, 8, 11, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22)


def _sky(rng, n=200):
    return rng.uniform(0, 2 * np.pi, n), np.deg2rad(rng.uniform(5, 85, n))


def _katpoint_correction(params, az, el):
    """katpoint's correction from the pointed (raw) to the requested (true) position, arcsec:
    minus its offset (it writes ``pointed = requested + offset``)."""
    d_az, d_el = katpoint.PointingModel(list(params)).offset(az, el)
    return -np.asarray(d_az) * ARCSEC_PER_RAD, -np.asarray(d_el) * ARCSEC_PER_RAD


def test_every_mapped_parameter_reads_as_katpoints_own_offset():
    rng = np.random.default_rng(31)
    params = np.zeros(22)
    params[np.array(MAPPED) - 1] = rng.normal(0, 60, len(MAPPED)) / ARCSEC_PER_RAD
    names, values = katpoint_to_tpoint(list(params))
    assert len(names) == len(MAPPED)
    az, el = _sky(rng)
    ours = corrections(np.array(values), names, az, el)
    theirs = _katpoint_correction(params, az, el)
    np.testing.assert_allclose(ours[0], theirs[0], atol=1e-9)
    np.testing.assert_allclose(ours[1], theirs[1], atol=1e-9)


def test_every_tpoint_term_with_a_parameter_writes_as_katpoints_offset():
    """All the names of :data:`TERMS`, aliases included (TF, ECEC and HECE add into P8)."""
    rng = np.random.default_rng(32)
    names = tuple(TERMS)
    values = rng.normal(0, 40, len(names))
    params = tpoint_to_katpoint(names, values)
    az, el = _sky(rng)
    ours = corrections(values, names, az, el)
    theirs = _katpoint_correction(params, az, el)
    np.testing.assert_allclose(ours[0], theirs[0], atol=1e-9)
    np.testing.assert_allclose(ours[1], theirs[1], atol=1e-9)


def test_what_has_no_counterpart_is_refused_by_name():
    with pytest.raises(InputError, match="no parameter for TX, HASA3"):
        tpoint_to_katpoint(["IA", "TX", "HASA3"], [1.0, 2.0, 3.0])
    scale = [0.0] * 22
    scale[8] = 1e-5
    with pytest.raises(InputError, match="P9 .*scale factor"):
        katpoint_to_tpoint(scale)
    sag = [0.0] * 22
    sag[1] = 1e-5
    with pytest.raises(InputError, match="P2 "):
        katpoint_to_tpoint(sag)


def test_files_round_trip_through_katpoint(tmp_path):
    rng = np.random.default_rng(33)
    params = np.zeros(22)
    params[np.array(MAPPED) - 1] = rng.normal(0, 300, len(MAPPED)) / ARCSEC_PER_RAD
    params[8], params[11] = 2.5e-5, -1.25e-6  # the scale factors: read and written as numbers
    path = tmp_path / "model.katpoint"
    path.write_text(format_katpoint(params, {"source": "test"}))
    with path.open() as handle:
        theirs = katpoint.PointingModel(handle)
    np.testing.assert_allclose(np.array(theirs.values()) * ARCSEC_PER_RAD,
                               params * ARCSEC_PER_RAD, atol=1e-4)  # fmt: skip
    # katpoint's own file and its one-line description read back as katpoint holds them
    buffer = io.StringIO()
    theirs.tofile(buffer)
    (tmp_path / "theirs.cfg").write_text(buffer.getvalue())
    (tmp_path / "theirs.txt").write_text(theirs.description + "\n")
    for name in ("theirs.cfg", "theirs.txt"):
        read, _ = read_katpoint(tmp_path / name)
        # katpoint writes angles to 0.1 arcsec
        expected = np.array(theirs.values()) * ARCSEC_PER_RAD
        np.testing.assert_allclose(np.array(read) * ARCSEC_PER_RAD, expected, atol=0.051)


@pytest.mark.parametrize(("text", "match"), [
    ("[header]\n[params]\np23 = 0:00:01\n", "unknown parameter"),
    ("[header]\n[params]\np1 = 1:xx\n", "not an angle"),
    ("[header]\n[params]\np9 = 0:00:01\n", "P9: .* not a number"),
    ("0 " * 23 + "\n", "katpoint has 22"),
])  # fmt: skip
def test_malformed_katpoint_files_are_input_errors(tmp_path, text, match):
    path = tmp_path / "bad.katpoint"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        read_katpoint(path)


@pytest.fixture(scope="module")
def mmt_fit():
    import isp_jax as ij
    from isp_jax.io import read_tpoint

    run = read_tpoint(MMT_RUN)
    result = ij.fit(ij.build_problem(run, model="tpoint", free="IA,IE,NPAE,CA,AN,AW,TF,HASA2"))
    return run, result


def test_a_fit_of_a_real_run_is_katpoints_own_fit(mmt_fit, tmp_path):
    """The MMT run fitted here and by katpoint's ``PointingModel.fit`` (its SVD least squares
    of the on-sky offsets) with P1, P3-P8 and P18: the same model, to 1e-6 arcsec; written as
    ``model.katpoint``, katpoint reads the values back and ``load_model`` the terms."""
    from isp_jax.apply.model import load_model

    run, result = mmt_fit
    used = ~run.masked
    az, el = run.obs_az[used], run.obs_el[used]
    d_az = (run.raw_az[used] - az + np.pi) % (2 * np.pi) - np.pi
    model = katpoint.PointingModel()
    model.fit(az, el, d_az, run.raw_el[used] - el, enabled_params=[1, 3, 4, 5, 6, 7, 8, 18])
    ours = np.array(tpoint_to_katpoint(result.names, result.value))
    np.testing.assert_allclose(ours * ARCSEC_PER_RAD, np.array(model.values()) * ARCSEC_PER_RAD,
                               atol=1e-6)  # fmt: skip
    path = write_katpoint(tmp_path / "model.katpoint", result.names, result.value)
    with path.open() as handle:
        read_back = katpoint.PointingModel(handle)
    np.testing.assert_allclose(np.array(read_back.values()) * ARCSEC_PER_RAD,
                               ours * ARCSEC_PER_RAD, atol=1e-4)  # fmt: skip
    loaded = load_model(path)
    assert loaded.kind == "tpoint" and set(loaded.names) == set(result.names)
    by_name = dict(zip(loaded.names, loaded.values, strict=True))
    for name, value in zip(result.names, result.value, strict=True):
        assert by_name[name] == pytest.approx(value, abs=1e-4)


@pytest.mark.slow
def test_cli_fit_writes_model_katpoint_when_every_term_maps(tmp_path):
    out = tmp_path / "fit"
    argv = [sys.executable, "-m", "isp_jax", "fit", str(MMT_RUN), "--terms",
            "IA,IE,NPAE,CA,AN,AW,TF", "--out", str(out)]  # fmt: skip
    subprocess.run(argv, check=True, capture_output=True, text=True, timeout=600)
    assert json.loads((out / "fit.json").read_text())["katpoint_file"] == "model.katpoint"
    with (out / "model.katpoint").open() as handle:
        assert katpoint.PointingModel(handle)["P1"] != 0.0
    # TX has no katpoint parameter: the report says so and no file is written
    out2 = tmp_path / "fit_tx"
    argv[-3] = "IA,IE,NPAE,CA,AN,AW,TF,TX"
    argv[-1] = str(out2)
    subprocess.run(argv, check=True, capture_output=True, text=True, timeout=600)
    assert not (out2 / "model.katpoint").exists()
    assert "katpoint's PointingModel has no parameter for TX" in (out2 / "report.md").read_text()
