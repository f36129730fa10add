"""Measured grids: reading, validation, writing."""

import re
from pathlib import Path

import numpy as np
import pytest

from isp_jax.data import (
    Grid,
    example_grid_path,
    load_input,
    paper_poses,
    parse_grid_spec,
    read_grid,
    require_enough,
    write_grid,
)
from isp_jax.errors import InputError

ARCSEC = np.pi / 648000
MMT = Path(__file__).parent / "data" / "mmt_k_and_e_20210821.dat"

CANONICAL = """\
# simulated: three poses
#  indented comment
turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec
-20,-20,-1523.5,12.25
0,0,,3
20,10,7.5,
"""


def _write(tmp_path, text, name="grid.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_paper_poses_are_the_63_points_elevation_major():
    omega_rad, alpha_rad = paper_poses()
    assert omega_rad.shape == alpha_rad.shape == (63,)
    assert omega_rad.dtype == np.float64
    np.testing.assert_allclose(np.degrees(omega_rad[:9]), np.arange(-20, 21, 5), atol=1e-12)
    np.testing.assert_allclose(np.degrees(alpha_rad[:9]), -20.0, atol=1e-12)
    np.testing.assert_allclose(np.unique(np.degrees(alpha_rad)), np.arange(-20, 11, 5), atol=1e-9)


def test_parse_grid_spec_paper_and_ranges():
    np.testing.assert_array_equal(parse_grid_spec("paper")[0], paper_poses()[0])
    omega_rad, alpha_rad = parse_grid_spec("-40:40:10, -20:20:20")
    assert omega_rad.shape == (27,)
    np.testing.assert_allclose(np.degrees(omega_rad[:9]), np.arange(-40, 41, 10), atol=1e-12)
    np.testing.assert_allclose(np.degrees(alpha_rad[[0, 9, 18]]), [-20, 0, 20], atol=1e-12)
    single_az, single_el = parse_grid_spec("5:5:1,0:0:1")
    np.testing.assert_allclose(np.degrees([single_az[0], single_el[0]]), [5, 0])


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "1:2:3",
        "-20:20:5",
        "a:b:c,0:1:1",
        "0:10:0,0:1:1",
        "10:0:1,0:1:1",
        "0:10:1,0:100:1",
        "0:10:1:3,0:1:1",
        "0:10:1,0:1:1,0:1:1",
        "nan:1:1,0:1:1",
    ],
)
def test_parse_grid_spec_rejects_malformed_specs(spec):
    with pytest.raises(InputError, match="grid spec"):
        parse_grid_spec(spec)


def test_example_grid_path_points_into_the_package():
    import isp_jax

    path = example_grid_path()
    assert path == Path(isp_jax.__file__).parent / "examples" / "paper_grid_simulated.csv"


def test_read_canonical_grid(tmp_path):
    grid = read_grid(_write(tmp_path, CANONICAL))
    assert grid.n_poses == 3
    assert grid.channels == ("az", "el")
    np.testing.assert_array_equal(grid.commands["turntable_az"], np.deg2rad([-20.0, 0.0, 20.0]))
    np.testing.assert_array_equal(grid.commands["platform_az"], -grid.commands["turntable_az"])
    np.testing.assert_array_equal(grid.commands["platform_el"], -grid.commands["turntable_el"])
    np.testing.assert_allclose(grid.readout_az[[0, 2]], np.array([-1523.5, 7.5]) * ARCSEC)
    assert np.isnan(grid.readout_az[1]) and np.isnan(grid.readout_el[2])
    np.testing.assert_array_equal(grid.mask("az"), [True, False, True])
    np.testing.assert_array_equal(grid.mask("el"), [True, True, False])
    assert grid.n_used == 4
    assert grid.comments == ("simulated: three poses", " indented comment")
    np.testing.assert_array_equal(grid.lines, [4, 5, 6])
    assert grid.source == str(tmp_path / "grid.csv")


def test_units_are_read_from_the_column_names(tmp_path):
    text = (
        "turntable_el_rad,turntable_az_deg,platform_az_deg,platform_el_deg,readout_el_deg\n"
        "0.1,30,-29,-5.5,0.01\n"
    )
    grid = read_grid(_write(tmp_path, text))
    assert grid.channels == ("el",)
    assert grid.readout_az is None and not grid.mask("az").any()
    assert grid.commands["turntable_el"][0] == 0.1
    np.testing.assert_allclose(grid.commands["platform_el"], np.deg2rad([-5.5]), rtol=1e-15)
    np.testing.assert_allclose(grid.readout_el, np.deg2rad([0.01]), rtol=1e-15)
    with pytest.raises(InputError, match="no readout_az column"):
        grid.readout("az")


def _random_grid(rng, n=40, *, opposite=False):
    az = rng.uniform(-np.pi, np.pi, n)
    el = rng.uniform(-np.pi / 2, np.pi / 2, n)
    readout_az = rng.normal(0.0, 300.0, n) * ARCSEC
    readout_az[::7] = np.nan
    commands = {
        "turntable_az": az,
        "turntable_el": el,
        "platform_az": -az if opposite else rng.uniform(-1, 1, n),
        "platform_el": -el if opposite else rng.uniform(-1, 1, n),
    }
    return Grid(
        commands,
        readout_az=readout_az,
        readout_el=rng.normal(0.0, 1e-5, n),
        comments=("simulated", "seed 20161771"),
    )


@pytest.mark.parametrize("opposite", [False, True])
def test_write_read_round_trips_float64_exactly(tmp_path, rng, opposite):
    grid = _random_grid(rng, opposite=opposite)
    path = write_grid(tmp_path / "out" / "g.csv", grid)
    back = read_grid(path)
    assert back == grid
    for name in ("turntable_az", "platform_el"):
        np.testing.assert_array_equal(back.commands[name], grid.commands[name])
    for name in ("readout_az", "readout_el"):
        np.testing.assert_array_equal(getattr(back, name), getattr(grid, name))
    header = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")][0]
    assert ("platform_az_deg" in header) is not opposite
    assert sorted(p.name for p in path.parent.iterdir()) == ["g.csv"]


def test_write_grid_keeps_human_decimals_and_adds_comments(tmp_path):
    grid = read_grid(_write(tmp_path, CANONICAL))
    path = write_grid(tmp_path / "again.csv", grid, comments=["refitted"])
    text = path.read_text()
    assert text.splitlines()[:3] == [
        "# simulated: three poses",
        "#  indented comment",
        "# refitted",
    ]
    assert "-20,-20,-1523.5,12.25" in text and "0,0,,3" in text
    assert read_grid(path).comments == (*grid.comments, "refitted")


def test_grid_equality_sees_a_one_ulp_change(rng):
    grid = _random_grid(rng)
    other = Grid(**{**grid.__dict__, "readout_el": np.nextafter(grid.readout_el, 1.0)})
    assert grid != other
    assert grid == Grid(**grid.__dict__)


def _err(tmp_path, text):
    with pytest.raises(InputError) as info:
        read_grid(_write(tmp_path, text))
    return info.value


HEAD = "turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec\n"


@pytest.mark.parametrize(
    ("text", "match", "line", "column"),
    [
        (HEAD + "0,0,1.5,2\n5,0,abc,2\n", "'abc' is not a number", 3, "readout_az_arcsec"),
        (HEAD + "0,0,nan,2\n", "write an empty cell for a missing readout", 2, "readout_az_arcsec"),
        (HEAD + "0,0,1,-inf\n", "write an empty cell", 2, "readout_el_arcsec"),
        (
            "turntable_az_deg,readout_az_arcsec\n0,1\n",
            "missing column turntable_el",
            1,
            "turntable_el",
        ),
        (
            "turntable_az_deg,turntable_el_deg,temperature_C\n0,0,1\n",
            "unknown column",
            1,
            "temperature_C",
        ),
        (
            "turntable_az_deg,turntable_el,readout_az_arcsec\n0,0,1\n",
            "has no unit",
            1,
            "turntable_el",
        ),
        (
            "turntable_az_deg,turntable_el_deg,readout_az_mrad\n0,0,1\n",
            "unknown unit",
            1,
            "readout_az_mrad",
        ),
        ("turntable_az_deg,turntable_el_deg\n0,0\n", "no readout column", 1, None),
        # a repeated pose is a repeated reading (tests/test_lack_of_fit.py); a σ column
        # needs a σ beside every measured readout
        (
            HEAD.replace("\n", ",sigma_az_arcsec\n") + "0,0,1,2,\n",
            "needs its sigma",
            2,
            "sigma_az_arcsec",
        ),
        (HEAD + "0,95,1,2\n", r"outside \[-90, 90\] deg", 2, "turntable_el_deg"),
        (HEAD + "400,0,1,2\n", r"outside \[-360, 360\]", 2, "turntable_az_deg"),
        (
            "turntable_az_deg,turntable_el_deg,readout_az_deg\n0,0,12\n",
            "unit mistake",
            2,
            "readout_az_deg",
        ),
        (HEAD + "0,0,1\n", "3 cells for 4 columns", 2, None),
        (HEAD + ",0,1,2\n", "empty angle cell", 2, "turntable_az_deg"),
        (HEAD, "no data rows", 1, None),
        ("# only a comment\n\n", "empty file", None, None),
        ("", "empty file", None, None),
        (
            "turntable_az_deg,turntable_el_deg,platform_az_deg,readout_az_arcsec\n0,0,0,1\n",
            "platform_el",
            1,
            None,
        ),
        (
            "turntable_az_deg,turntable_az_rad,readout_az_arcsec\n0,0,1\n",
            "repeats",
            1,
            "turntable_az_rad",
        ),
    ],
)
def test_bad_grids_get_one_clear_message(tmp_path, text, match, line, column):
    err = _err(tmp_path, text)
    assert err.line == line
    assert err.column == column
    assert str(tmp_path / "grid.csv") in str(err)
    assert re.search(match, str(err)), str(err)


def test_unknown_column_message_lists_the_known_names(tmp_path):
    err = _err(tmp_path, "turntable_az_deg,turntable_el_deg,az_err_arcsec\n0,0,1\n")
    for name in ("turntable_az", "platform_el", "readout_az", "readout_el"):
        assert name in str(err)


def test_binary_missing_and_tpoint_files_are_refused(tmp_path):
    binary = tmp_path / "grid.npy"
    binary.write_bytes(np.arange(4.0).tobytes())
    with pytest.raises(InputError, match="binary file"):
        read_grid(binary)
    latin = tmp_path / "latin.csv"
    latin.write_bytes(b"turntable_az_deg\xb0\n")
    with pytest.raises(InputError, match="not a UTF-8"):
        read_grid(latin)
    with pytest.raises(InputError, match="no such file"):
        read_grid(tmp_path / "absent.csv")
    with pytest.raises(InputError, match="the command line's --format tpoint"):
        read_grid(MMT)


def test_require_enough_counts_usable_readouts(tmp_path):
    grid = read_grid(_write(tmp_path, CANONICAL))
    require_enough(grid, 4)
    with pytest.raises(InputError, match="4 usable readouts for 5 free parameters") as info:
        require_enough(grid, 5)
    assert info.value.path == grid.source
    with pytest.raises(InputError, match="2 usable readouts for 3 free"):
        require_enough(2, 3, path="x.csv")


def test_load_input_detects_the_format(tmp_path):
    grid_path = _write(tmp_path, CANONICAL)
    assert isinstance(load_input(grid_path), Grid)
    assert isinstance(load_input(grid_path, format="grid"), Grid)
    run = load_input(MMT)
    assert type(run).__name__ == "PointingRun"
    with pytest.raises(InputError, match="format must be"):
        load_input(grid_path, format="xlsx")


def test_simulated_grid_angles_write_as_the_integers_they_are(tmp_path):
    """Regression: np.deg2rad rounded twice, so a simulated grid wrote 14.999999999999998."""
    omega, alpha = parse_grid_spec("-20:20:5,-20:10:5")
    nan = np.full(omega.shape, np.nan)
    grid = Grid.from_poses(
        "paper",
        omega,
        alpha,
        readout_az=nan + 0.0,
        readout_el=None,
        source="test",
        comments=(),
        lines=np.arange(omega.size),
    )
    path = tmp_path / "g.csv"
    write_grid(path, grid)
    angles = [line.split(",")[:2] for line in path.read_text().splitlines()[1:]]
    assert all(float(a).is_integer() and "." not in a for row in angles for a in row)
