"""The input formats as reader objects (isp_jax/io/formats.py): the registry, detection
through it, the one entry load_input, and what adding a format takes."""

from pathlib import Path

import numpy as np
import pytest

from isp_jax.data import example_grid_path, load_input, read_grid
from isp_jax.errors import InputError
from isp_jax.io import formats
from isp_jax.io.format_base import SURE, InputFormat
from isp_jax.io.formats import FALLBACK, INPUT_FORMATS, get_format, sniff_format
from isp_jax.io.tpoint_file import PointingRun

DATA = Path(__file__).parent / "data"
AUXTEL = DATA / "auxtel_20220406.dat"
MMT_LOG = DATA / "mmt_raw_20230702.dat"


def test_the_format_choices_are_a_contract():
    assert tuple(INPUT_FORMATS) == ("grid", "tpoint", "mmtlog")
    assert all(INPUT_FORMATS[n].name == n and INPUT_FORMATS[n].help for n in INPUT_FORMATS)
    assert FALLBACK in INPUT_FORMATS


@pytest.mark.parametrize(
    ("path", "name", "source_kind"),
    [(example_grid_path(), "grid", "grid"), (AUXTEL, "tpoint", "run"), (MMT_LOG, "mmtlog", "run")],
)
def test_each_real_file_is_detected_and_read_by_its_reader(path, name, source_kind):
    """Detection goes through the readers; the source carries its own format's name."""
    assert sniff_format(path.read_text(encoding="latin-1")) == name
    source = load_input(path)
    assert source.format == name and source.source_kind == source_kind
    assert load_input(path, name).n_obs == source.n_obs


def test_an_mmt_log_is_labelled_mmtlog_not_tpoint():
    run = load_input(MMT_LOG)
    assert run.format == "mmtlog" and run.describe()["format"] == "mmtlog"
    assert load_input(AUXTEL).describe()["format"] == "tpoint"


@pytest.mark.parametrize(
    ("path", "named"), [(AUXTEL, "grid"), (MMT_LOG, "tpoint"), (AUXTEL, "mmtlog")]
)
def test_a_file_of_another_format_is_refused_naming_it(path, named):
    detected = sniff_format(path.read_text(encoding="latin-1"))
    with pytest.raises(InputError, match=f"looks like format '{detected}'"):
        load_input(path, named)


def test_read_grid_refuses_a_tpoint_run_with_its_format():
    with pytest.raises(InputError, match="--format tpoint"):
        read_grid(AUXTEL)


def test_an_unknown_format_lists_the_formats():
    with pytest.raises(InputError, match="grid, tpoint, mmtlog"):
        get_format("csv")
    with pytest.raises(InputError, match="grid, tpoint, mmtlog"):
        load_input(AUXTEL, "csv")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("! a comment\n:ALTAZ\n", "tpoint"),
        ("! only comments\n! here\n", "tpoint"),  # likely TPOINT, no line sure
        ("! a note\nturntable_az_deg,turntable_el_deg,readout_az_arcsec\n1,2,3\n", "grid"),
        ("# a grid\nturntable_az_deg,readout_az_arcsec\n", "grid"),
        ("CAT:  FK5-0711 18:55:20.111\nRAA: 77.3 347.2\n", "mmtlog"),
        ("1 2 3 4\nEND\n", "tpoint"),
        ("", "grid"),
    ],
)
def test_the_first_sure_line_decides_else_the_likely_format_else_a_grid(text, expected):
    assert sniff_format(text) == expected


class _Lines(InputFormat):
    """A toy format: ``XY: x y`` lines, a pointing run of one star per line."""

    name = "xy"
    help = "toy XY lines"

    def sniff_line(self, line):
        return SURE if line.startswith("XY:") else 0

    def read(self, path, setup="paper"):
        rows = [ln.split()[1:] for ln in Path(path).read_text().splitlines() if ln.strip()]
        deg = np.deg2rad(np.array(rows, dtype=np.float64))
        x, y = deg[:, 0], deg[:, 1]
        return PointingRun(x, y, x, y, np.zeros(len(rows), bool), source=str(path), format="xy")


def test_adding_a_format_is_one_reader_and_one_registry_entry(tmp_path, monkeypatch):
    """Registering a reader is all it takes: it is detected, named and read."""
    monkeypatch.setitem(formats.INPUT_FORMATS, "xy", _Lines())
    path = tmp_path / "stars.txt"
    path.write_text("XY: 10 40\nXY: 20 50\nXY: 30 60\n")
    run = load_input(path)
    assert run.format == "xy" and run.n_obs == 3
    np.testing.assert_allclose(np.degrees(run.obs_el), [40.0, 50.0, 60.0])
    with pytest.raises(InputError, match="looks like format 'xy'"):
        load_input(path, "tpoint")
