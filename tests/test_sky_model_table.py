"""The pointing guide states the out-of-sample table of experiments/sky_model_table.py from
its JSON: every figure of the section is in the JSON, and the table holds every method."""

import json
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TABLE = ROOT / "experiments" / "results" / "sky_model_table.json"
GUIDE = ROOT / "docs" / "guides" / "pointing-tpoint.md"
METHODS = ("standard", "stepwise", "fdr", "smooth", "auto")


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, float):
        yield obj


def _section() -> str:
    text = GUIDE.read_text(encoding="utf-8")
    start = text.index("### Models that predict held-out stars")
    return text[start : text.index("\n## ", start)]


def test_every_figure_of_the_guide_section_is_in_the_table():
    table = json.loads(TABLE.read_text())
    known = {f"{x:.2f}" for x in _numbers(table)}
    prose = _section().split("```", 2)[-1]  # after the code block that prints the table
    figures = re.findall(r"(\d+\.\d\d)″", prose)
    assert len(figures) >= 8
    assert set(figures) <= known, sorted(set(figures) - known)


def test_the_table_scores_every_method_on_every_run():
    table = json.loads(TABLE.read_text())
    assert {r["run"] for r in table["runs"]} >= {
        "auxtel_20200125",
        "auxtel_20200219",
        "auxtel_20200314",
        "auxtel_20220406",
    }
    for row in table["runs"]:
        for method in METHODS:
            cell = row["methods"][method]
            assert np.isfinite(cell["nested_loo_rms_arcsec"])
            assert np.isfinite(cell["leave_block_out_rms_arcsec"])
        # the goal on every run: auto within 10 % of the best method measured
        best = min(row["methods"][m]["nested_loo_rms_arcsec"] for m in METHODS)
        assert row["methods"]["auto"]["nested_loo_rms_arcsec"] <= 1.10 * best, row["run"]
        if row["n_stars"] < 20:  # the goal on small runs: never 5 % worse than the standard
            auto, standard = (
                row["methods"][m]["nested_loo_rms_arcsec"] for m in ("auto", "standard")
            )
            assert auto <= 1.05 * standard
