"""The Source protocol (isp_jax/io/source.py): grids and pointing runs answer what fit,
sample, design and the reports ask, and no module above the io layer tests their type."""

import ast
from pathlib import Path

import numpy as np
import pytest

from isp_jax import build_problem
from isp_jax.data import Grid, example_grid_path, load_input, read_grid
from isp_jax.errors import InputError
from isp_jax.io.source import Source, is_source
from isp_jax.io.tpoint_file import mask_lines

ROOT = Path(__file__).parent.parent / "isp_jax"
#: the io layer, where the source types are defined and may test their own type
HOME = (ROOT / "io", ROOT / "data.py")
TYPES = {"Grid", "PointingRun"}
AUXTEL = Path(__file__).parent / "data" / "auxtel_20220406.dat"


def type_tests(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of each ``isinstance(x, Grid | PointingRun ...)`` in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance":
            names = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
            names |= {n.attr for n in ast.walk(node.args[1]) if isinstance(n, ast.Attribute)}
            if names & TYPES:
                found.append((node.lineno, ast.unparse(node)))
    return found


MODULES = sorted(p for p in ROOT.rglob("*.py") if not any(p == h or h in p.parents for h in HOME))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT.parent)))
def test_no_module_above_io_tests_the_type_of_a_source(path):
    found = type_tests(path.read_text(encoding="utf-8"))
    assert not found, (
        f"{path.relative_to(ROOT.parent)}: "
        + "; ".join(f"line {n}: {t}" for n, t in found)
        + " -- ask the source (isp_jax.io.source.Source: source_kind, used_readouts, ...)"
    )


@pytest.mark.parametrize(
    "code",
    ["isinstance(s, Grid)", "isinstance(s, Grid | PointingRun)", "isinstance(s, (data.Grid,))"],
)
def test_the_checker_sees_a_type_test(code):
    assert type_tests(code)


def test_grids_and_runs_are_sources_and_paths_are_not():
    grid, run = read_grid(example_grid_path()), load_input(AUXTEL)
    assert isinstance(grid, Source) and isinstance(run, Source)
    assert is_source(grid) and is_source(run)
    assert not is_source(str(AUXTEL)) and not is_source(AUXTEL) and not is_source(None)
    assert (grid.source_kind, run.source_kind) == ("grid", "run")


def test_used_readouts_are_the_measured_cells():
    grid = read_grid(example_grid_path())
    readout_el = grid.readout_el.copy()
    readout_el[[0, 5]] = np.nan
    partial = Grid(grid.commands, grid.readout_az, readout_el)
    used = partial.used_readouts(("az", "el"))
    assert used.shape == (grid.n_poses, 2)
    assert used[:, 0].all() and used[:, 1].sum() == grid.n_poses - 2
    assert int(used.sum()) == partial.n_used

    run = load_input(AUXTEL)
    masked = mask_lines(run, [int(run.lines[0]), int(run.lines[3])])
    used = masked.used_readouts(("az", "el"))
    assert used.shape == (run.n_obs, 2)
    np.testing.assert_array_equal(used[:, 0], ~masked.masked)
    assert int(used.sum()) == 2 * masked.n_used


def test_describe_is_the_input_block():
    grid, run = read_grid(example_grid_path()), load_input(AUXTEL)
    assert grid.describe() == {"format": "grid", "n_poses": 63, "n_used": grid.n_used}
    info = run.describe()
    assert info["format"] == "tpoint" and info["n_poses"] == run.n_obs
    assert info["n_used"] == int(np.sum(~run.masked)) and info["caption"] == run.caption


def test_build_problem_refuses_what_is_no_source():
    with pytest.raises(InputError, match="Grid or a PointingRun"):
        build_problem({"readout_az": [1.0]})
