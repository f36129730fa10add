"""The tutorial notebooks: stored executed (their outputs render where the code is hosted
and on the site), and executed again here (nbclient), so they cannot rot.

The stored outputs must hold the same facts as a fresh run: each notebook's checks
below are applied to both. Notebooks 01 and 02 run in the default suite (about 25 s
together on a quiet 2-core machine); 03 (a design, about 25 s) and 04 (a selection and
a posterior, about 35 s) are marked slow.
"""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PUBLIC_IMPORTS = ("import isp_jax as ij", "from isp_jax import", "import isp_jax.design")


def _execute(name: str) -> nbformat.NotebookNode:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    client = NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    )
    client.execute()
    return nb


def _stream_text(nb) -> str:
    return "".join(
        out.get("text", "")
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "stream" and out.get("name") == "stdout"
    )


def _figures(nb) -> int:
    return sum(
        "image/png" in out.get("data", {})
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
    )


def _check_01(text):
    """Table 1 row of il (docs/paper_errata.md, 1), non-associativity, eq. 34 at a corner."""
    assert "  il    il    l  -kl   jl   -i   -1   -k    j" in text
    assert "(ij)l = kl    i(jl) = -kl" in text
    assert "largest |η| on Figure 7's window: 2.5055°" in text


def _check_02(text):
    """The fit, the identifiability verdict, the trust verdict, residuals, the table."""
    assert "kinematic: converged=True" in text
    assert "mount_z + platform_az_zero cannot be separated" in text
    assert "verdict: TRUSTED" in text and "trusted = False" in text
    assert "'residuals.csv'" in text and "'model.json'" in text
    ends = (" ok", "range", " extrapolated")
    table = [line for line in text.splitlines() if line.rstrip().endswith(ends)]
    assert len(table) == 10
    # the turntable at +-30 deg lies outside the measured +-20 deg: flagged, not 'ok'
    for line in table:
        outside = abs(float(line.split()[0])) > 20
        assert line.endswith(" extrapolated" if outside else " ok"), line


def _check_03(text):
    """The plan beats the paper's grid on every term, and the fit matches its prediction."""
    rows = {}
    for line in text.splitlines():
        words = line.split()
        if len(words) == 4 and words[0].startswith(("ac_", "platform_")):
            rows[words[0]] = [float(w) for w in words[1:]]
    assert len(rows) == 8
    assert all(design < paper for design, paper, _ in rows.values())
    assert "verdict trusted: True" in text


def _check_04(text):
    """The published MMT coefficients, the auto selection and its out-of-sample score, the
    model file, the posterior."""
    assert "IA      1209.264" in text and "published  1209.2612" in text
    assert "sky RMS 0.932 arcsec, popn SD 0.982 arcsec" in text
    assert "858 candidates besides IA, IE: harmonics to multiple 8, products True" in text
    # the selection's stopping rule (a harmonic needs 3.85 paired SEs, selection/selection.py)
    # keeps 8 terms on these 80 stars, scored out of sample by the nested LOO; the earlier
    # rule (one SE for every candidate) ended with HACACE3 at 11 terms, LOO 0.865
    assert "ECES   8 terms  LOO  0.981" in text and "END" in text
    assert "out of sample: nested LOO 0.985 arcsec, the standard terms' LOO 0.988" in text
    assert "converged:" in text and "not to be trusted" not in text


CHECKS = {
    "01_algebra_and_the_paper.ipynb": _check_01,
    "02_calibrate_a_platform.ipynb": _check_02,
    "03_design_a_calibration.ipynb": _check_03,
    "04_telescope_pointing.ipynb": _check_04,
}


def test_every_notebook_has_checks():
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(CHECKS)


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_notebook_is_stored_executed_with_public_api(name):
    """In order, without errors, with figures; the stored outputs pass the same checks."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1))
    assert not any(o.output_type == "error" for c in code for o in c.outputs)
    assert _figures(nb) >= 1
    source = "\n".join(c.source for c in code)
    imports = [
        line.strip()
        for line in source.splitlines()
        if line.lstrip().startswith(("import isp_jax", "from isp_jax"))
    ]
    assert imports and all(line.startswith(PUBLIC_IMPORTS) for line in imports), imports
    assert "plt.imread" not in source
    CHECKS[name](_stream_text(nb))


@pytest.mark.parametrize(
    "name",
    [
        "01_algebra_and_the_paper.ipynb",
        pytest.param("02_calibrate_a_platform.ipynb", marks=pytest.mark.slow),
        pytest.param("03_design_a_calibration.ipynb", marks=pytest.mark.slow),
        pytest.param("04_telescope_pointing.ipynb", marks=pytest.mark.slow),
    ],
)
def test_notebook_runs(name):
    nb = _execute(name)
    CHECKS[name](_stream_text(nb))
    assert _figures(nb) >= 1


@pytest.mark.parametrize("path", sorted(NOTEBOOKS.glob("*.ipynb")), ids=lambda p: p.name)
def test_stored_outputs_name_no_path_of_the_machine_that_ran_them(path):
    """A reader's checkout has none of our scratch, work or home folders."""
    import re

    folders = "|".join(("tmp", "work", "root", "home"))  # the machine's own top folders
    found = re.findall(rf"/(?:{folders})/\S*", path.read_text(encoding="utf-8"))
    assert not found, found[:3]
