"""Reading TPOINT ALTAZ runs."""

from pathlib import Path

import numpy as np
import pytest

from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.io import PointingRun, north_to_south_azimuth, read_tpoint, south_to_north_azimuth

MMT = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"

SMALL = """\
! a small run written for the tests
! second comment
Test run, two good stars and one masked
: ALTAZ
: NODA
-33 30 00.0 2024 3 1 10.0 800 1200.0 0.5
180.0 45.0 180.1 45.05 12.5 rot
 90.0 30.0  90.1 30.05   ; a trailing comment
; 270.0 60.0 270.1 60.05
  0.0 70.0   0.1 70.05
END
1 2 3
"""


def _write(tmp_path, text, name="run.dat"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _err(tmp_path, text) -> InputError:
    with pytest.raises(InputError) as info:
        read_tpoint(_write(tmp_path, text))
    return info.value


def test_mmt_run_reads_all_80_stars_without_end():
    run = read_tpoint(MMT)
    assert isinstance(run, PointingRun)
    assert run.n_obs == 80 and run.n_used == 80
    assert run.caption == "MMT Pointing Data from 08/21/2021"
    assert run.options == ("ALTAZ",)
    assert run.has_end is False
    assert run.site["date"] == "2021-08-21"
    np.testing.assert_allclose(run.site["latitude_deg"], 31 + 41 / 60 + 19.6 / 3600)
    assert run.site["temperature_C"] == 13.0 and run.site["pressure_mbar"] == 741.0
    assert run.site["height_m"] == 2608.0 and run.site["relative_humidity"] == 0.75
    assert run.lines[0] == 21 and run.lines[-1] == 100
    assert 'This data set has a -5.9" offset in EL applied to correct for offset in' in (
        run.comments
    )


def test_mmt_azimuth_is_converted_from_south_to_north_once():
    run = read_tpoint(MMT)
    # first star: observed A_S = 192.3860283 deg -> A_N = 180 - A_S = -12.3860283 (the raw
    # log's TAA: azimuth); raw -167.2778909 -> 347.2778909 (the log's RAA: azimuth)
    np.testing.assert_allclose(np.degrees(run.obs_az[0]), 360 - 12.3860283, atol=1e-9)
    np.testing.assert_allclose(np.degrees(run.raw_az[0]), 347.2778909, atol=1e-9)
    np.testing.assert_allclose(np.degrees(run.obs_el[0]), 77.3468410111111, atol=1e-12)
    assert np.all((run.obs_az >= 0) & (run.obs_az < 2 * np.pi))


def test_south_to_north_azimuth_keeps_east_at_90_and_swaps_the_sense():
    """Regression: it added 180 deg, which mirrored East and West (North=0, West=90)."""
    deg = np.array([0.0, 90.0, 180.0, 270.0, -90.0, 359.0, 1.0])
    north = np.degrees(south_to_north_azimuth(np.deg2rad(deg)))
    # South -> 180, East -> 90, North -> 0, West -> 270; one degree East of South -> 179
    np.testing.assert_allclose(north, [180.0, 90.0, 0.0, 270.0, 270.0, 181.0, 179.0], atol=1e-12)
    back = np.degrees(north_to_south_azimuth(np.deg2rad(north)))
    np.testing.assert_allclose(np.mod(back - deg + 180, 360) - 180, 0.0, atol=1e-12)


def test_small_run_masks_comments_extras_and_end(tmp_path):
    run = read_tpoint(_write(tmp_path, SMALL))
    assert run.n_obs == 4 and run.n_used == 3
    np.testing.assert_array_equal(run.masked, [False, False, True, False])
    assert run.extra == (("12.5", "rot"), (), (), ())
    assert run.options == ("ALTAZ", "NODA")
    assert run.has_end is True
    np.testing.assert_array_equal(run.lines, [7, 8, 9, 10])
    assert "a trailing comment" in run.comments
    assert run.comments[:2] == ("a small run written for the tests", "second comment")
    np.testing.assert_allclose(run.site["latitude_deg"], -33.5)
    np.testing.assert_allclose(np.degrees(run.obs_az), [0.0, 90.0, 270.0, 180.0], atol=1e-12)
    np.testing.assert_allclose(np.degrees(run.raw_el), [45.05, 30.05, 60.05, 70.05])


@pytest.mark.parametrize(
    ("text", "match", "line"),
    [
        (
            SMALL.replace("180.0 45.0 180.1 45.05 12.5 rot", "180.0 45.0 180.1"),
            "needs 4 columns",
            7,
        ),
        (SMALL.replace("90.0 30.0  90.1", "90.0 3O.0  90.1"), "'3O.0' is not a number", 8),
        (SMALL.replace("90.0 30.0  90.1", "90.0 nan  90.1"), "not a finite number", 8),
        (SMALL.replace("0.0 70.0   0.1 70.05", "0.0 70.0 0.1 97.0"), "outside", 10),
        (SMALL.replace("; 270.0 60.0 270.1 60.05", "; 270.0 60.0 270.1"), "needs 4 columns", 9),
        (SMALL.replace("-33 30 00.0 2024", "-33 xx 00.0 2024"), "site record", 6),
        (SMALL.replace("-33 30 00.0 2024 3 1 10.0 800 1200.0 0.5", "-33 30"), "latitude", 6),
        (SMALL.replace("-33 30 00.0", "-33 75 00.0"), "not a latitude", 6),
    ],
)
def test_malformed_runs_get_one_message_with_the_line(tmp_path, text, match, line):
    err = _err(tmp_path, text)
    assert err.line == line
    assert match in str(err)
    assert f"line {line}" in str(err)


@pytest.mark.parametrize("mount", ["GERMAN", "GIMBAL"])
def test_other_mounts_are_not_supported(tmp_path, mount):
    err = _err(tmp_path, SMALL.replace(": ALTAZ", f": {mount}"))
    assert "not supported" in str(err) and mount in str(err)


def test_a_run_without_mount_option_is_read_as_equatorial(tmp_path):
    err = _err(tmp_path, SMALL.replace(": ALTAZ\n", ""))
    assert "equatorial observation needs 14 columns" in str(err)
    assert "without ': ALTAZ'" in str(err)


def test_empty_incomplete_and_wrong_files(tmp_path):
    assert "empty file" in str(_err(tmp_path, "! only comments\n"))
    assert "no site record" in str(_err(tmp_path, "caption\n: ALTAZ\n"))
    assert "no observations" in str(_err(tmp_path, "caption\n: ALTAZ\n+31 41 19.6\nEND\n"))
    grid = "turntable_az_deg,turntable_el_deg,readout_az_arcsec\n0,0,1\n"
    assert "the command line's --format grid" in str(_err(tmp_path, grid))
    binary = tmp_path / "run.bin"
    binary.write_bytes(b"\x00\x01\x02")
    with pytest.raises(InputError, match="binary"):
        read_tpoint(binary)
    with pytest.raises(InputError, match="no such file"):
        read_tpoint(tmp_path / "absent.dat")


def test_a_missing_caption_is_tolerated(tmp_path):
    run = read_tpoint(_write(tmp_path, ": ALTAZ\n+31 41 19.6\n10 20 10.1 20.1\n"))
    assert run.caption == "" and run.n_obs == 1 and run.has_end is False


def test_load_input_detects_tpoint_runs(tmp_path):
    assert isinstance(load_input(MMT), PointingRun)
    assert isinstance(load_input(_write(tmp_path, SMALL), format="tpoint"), PointingRun)
    with pytest.raises(InputError, match="the command line's --format tpoint"):
        load_input(MMT, format="grid")


def test_a_masked_line_of_nan_values_stays_masked_and_is_listed(tmp_path):
    """An observatory writes ``nan`` for a star it lost, on a masked line: the run reads,
    the line is counted and listed; an unmasked ``nan`` is still refused, and so is a
    masked line without its four columns (test_malformed_runs_get_one_message_with_the_line)."""
    text = SMALL.replace("; 270.0 60.0 270.1 60.05",
                         "; 270.0 60.0 00000000nan nan\n;  10.0 20.0 nan nan 1.0")  # fmt: skip
    run = read_tpoint(_write(tmp_path, text))
    assert run.n_obs == 3 and not run.masked.any()
    assert [line for line, _ in run.unread_masked] == [9, 10]
    assert "00000000nan" in run.unread_masked[0][1]
    bad = SMALL.replace("; 270.0 60.0 270.1 60.05", "270.0 60.0 nan 60.05")
    assert "not a finite number" in str(_err(tmp_path, bad))
    from isp_jax.report.pointing import masked_lines_markdown
    from isp_jax.workflows.fit_json import masked_lines

    block = masked_lines(run)
    assert block == {"n": 2, "lines": [], "unread": [
        {"line": 9, "text": "270.0 60.0 00000000nan nan"},
        {"line": 10, "text": "10.0 20.0 nan nan 1.0"}]}  # fmt: skip
    assert "Masked lines (not fitted): 2; lines 9, 10 masked" in masked_lines_markdown(block)[0]


@pytest.mark.slow
def test_a_fit_lists_its_masked_lines_in_fit_json_and_the_report(tmp_path):
    import json

    from isp_jax.cli import main

    source = Path(__file__).parent / "data" / "auxtel_20220406.dat"
    lines = source.read_text().splitlines()
    lines[5] = "; " + lines[5]  # a masked star
    lines.insert(7, "; 010.5 37.4 00000000nan 00000000nan 000.44 ; [0030] lost")
    path = _write(tmp_path, "\n".join(lines) + "\n")
    assert main(["fit", str(path), "--out", str(tmp_path / "out")]) == 0
    block = json.loads((tmp_path / "out" / "fit.json").read_text())["masked_lines"]
    assert block["n"] == 2 and block["lines"] == [6]
    assert [u["line"] for u in block["unread"]] == [8]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Masked lines (not fitted): 2; stars on lines 6; lines 8 masked" in report
