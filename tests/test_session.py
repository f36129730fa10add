"""PointingSession: a TPOINT-style loop (LOSE, MASK, UNMASK, USE, FIT) gives numpy's
least squares of the same terms on the same stars; a refit after a mask compiles
nothing; bad requests are InputErrors naming what is wrong."""

import os
import xml.etree.ElementTree as ET

import jax
import numpy as np
import pytest

import isp_jax
from isp_jax.errors import InputError
from isp_jax.units import ARCSEC

RUN = "tests/data/auxtel_20220406.dat"
SVG = "{http://www.w3.org/2000/svg}"


def _numpy_fit(run, masked):
    """IA, IE, CA, AN, AW written out here (on the sky: dA cos E, dE; A from North)."""
    used = ~masked
    a, e = run.obs_az[used], run.obs_el[used]
    one, zero = np.ones_like(e), np.zeros_like(e)
    columns = [
        (np.cos(e), zero),  # IA
        (zero, one),  # IE
        (one, zero),  # CA: sec E times cos E
        (np.sin(a) * np.sin(e), np.cos(a)),  # AN
        (-np.cos(a) * np.sin(e), np.sin(a)),  # AW
    ]
    matrix = np.column_stack([np.concatenate(c) for c in columns])
    d_az = np.angle(np.exp(1j * (run.obs_az[used] - run.raw_az[used])))
    target = np.concatenate([d_az * np.cos(e), run.obs_el[used] - run.raw_el[used]]) / ARCSEC
    return np.linalg.lstsq(matrix, target, rcond=None)[0]


@pytest.fixture(scope="module")
def session():
    return isp_jax.PointingSession(RUN, terms="IA,IE,CA,AN,AW,TF")


def test_a_tpoint_style_loop_gives_numpys_least_squares(session):
    run = session.run
    session.remove("TF").mask(int(run.lines[3]), int(run.lines[10]))
    masked = np.zeros(run.n_obs, bool)
    masked[[3, 10]] = True
    got = session.fit()
    assert session.terms == ("IA", "IE", "CA", "AN", "AW")
    np.testing.assert_allclose(got.value, _numpy_fit(run, masked), rtol=0, atol=1e-8)
    assert session.statistics()["n_stars"] == run.n_obs - 2
    session.unmask(int(run.lines[3])).add("TF").remove("TF")
    masked[3] = False
    np.testing.assert_allclose(session.fit().value, _numpy_fit(run, masked), rtol=0, atol=1e-8)
    assert session.masked_lines == (int(run.lines[10]),)
    residuals = session.residuals()
    assert residuals["r_az"].shape == (run.n_obs,) and residuals["masked"].sum() == 1
    assert "sky RMS" in session.summary() and "AW" in session.summary()


def test_a_refit_after_masking_a_star_compiles_nothing(session):
    session.fit()
    events = []

    def listen(name, secs, **kw):
        events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        session.mask(int(session.run.lines[20])).fit()
        session.unmask(int(session.run.lines[20])).fit()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert [e for e in events if "compil" in e or "lower" in e or "mlir" in e] == []


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (lambda s: s.add("NOSUCH"), "NOSUCH"),
        (lambda s: s.remove("HESE3"), "not fitted: HESE3"),
        (lambda s: s.mask(99999), "99999"),
        (lambda s: s.plot("x.svg", kind="polar"), "kind"),
        (lambda s: s.plot("x.png"), "SVG"),
    ],
)
def test_bad_requests_are_input_errors(action, match):
    with pytest.raises(InputError, match=match):
        action(isp_jax.PointingSession(RUN))


def test_the_plots_are_svg_files_a_notebook_shows(tmp_path):
    session = isp_jax.PointingSession(RUN).mask(14)
    for kind in ("sky", "axes", "histogram"):
        shown = session.plot(tmp_path / f"{kind}.svg", kind)
        assert shown.path == tmp_path / f"{kind}.svg" and os.fspath(shown) == str(shown.path)
        assert shown._repr_svg_() == shown.path.read_text(encoding="utf-8")
        root = ET.fromstring(shown._repr_svg_())
        masked = [c for c in root.iter(f"{SVG}circle") if c.get("class") == "masked"]
        assert len(masked) == (2 if kind == "sky" else 4 if kind == "axes" else 0)


@pytest.mark.slow  # a whole result folder: report and figures (about 10 s here)
def test_the_result_folder_of_the_session_is_the_fit_of_its_state(tmp_path):
    session = isp_jax.PointingSession(RUN).mask(14)
    result = session.write(tmp_path / "out", compile_cache=False)
    assert result.fit_json["verdict"]["trusted"]
    np.testing.assert_allclose(result.fit.value, session.result.value, rtol=0, atol=1e-9)
