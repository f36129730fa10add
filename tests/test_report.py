"""The fit report (isp_jax.report): Markdown, the HTML converter, figures and the writer."""

import base64
import json
import re

import numpy as np
import pytest

from isp_jax.build import build_problem
from isp_jax.fitting import fit
from isp_jax.report import (
    PAPER_TABLE2_DEG,
    markdown_to_html,
    render_markdown,
)
from isp_jax.report.fit_report import stat_in_deg, strong_correlations
from isp_jax.report.plot_model import plot_correlation
from isp_jax.simulate import simulate_grid
from isp_jax.workflows.fit import CalibrationResult


def write_fit_outputs(out, result, source):
    """The result folder of the fit ``result`` of ``source``, as the fit workflow writes it."""
    return CalibrationResult.of_fit(result, source).write(out) / "report.md"


def _stats(mean, variance, top, bottom):
    return {"mean": mean, "variance": variance, "max": top, "min": bottom,
            "rms": float(np.sqrt(mean**2 + variance)), "unit": "arcsec", "n": 63}  # fmt: skip


def _fit_json(*, converged=True, identifiable=True):
    names = ["a_zero", "b_tilt"]
    corr = [[1.0, -0.97], [-0.97, 1.0]] if identifiable else None
    stderr = (1.5, 2.5) if identifiable else (None, None)
    return {
        "model": "kinematic", "setup": "paper", "solver": "lm", "robust": None,
        "converged": converged, "iterations": 7,
        "message": "converged" if converged else "the maximum number of steps was reached",
        "dof": 61, "residual_variance": 4.0 if identifiable else None,
        "parameters": {
            "a_zero": {"value": 12.25, "stderr": stderr[0], "unit": "arcsec", "free": True},
            "b_tilt": {"value": -3.5, "stderr": stderr[1], "unit": "arcsec", "free": True},
            "c_fixed": {"value": 0.0, "stderr": None, "unit": "arcsec", "free": False},
        },
        "correlation": {"names": names, "matrix": corr},
        "residuals": {"az": {
            "before": _stats(-613.08, 0.1379 * 3600**2, 2496.6, -5619.6),
            "eta_only": _stats(-602.64, 0.0492 * 3600**2, 898.56, -2116.8),
            "after": _stats(0.0, 4.0, 3.1, -2.9),
        }},
        "identifiability": {
            "identifiable": identifiable, "condition_number": 12.0,
            "verdict": "all 2 free terms are identifiable from this grid" if identifiable else
            "NOT identifiable: the grid determines only 1 of 2 free terms",
            "combinations": [] if identifiable else [{"text": "a_zero + b_tilt not separable"}],
            "suggestion": "" if identifiable else "fix b_tilt (e.g. at 0 arcsec)",
        },
    }  # fmt: skip


PROVENANCE = {"path": "grid.csv", "format": "grid", "n_poses": 63, "n_used": 63,
              "comments": ["SIMULATED <test>"], "embedded_example": False}  # fmt: skip


def test_table2_statistics_in_degrees():
    """Table 2 units: mean etc. in degrees, variance in (°)² (arcsec² / 3600²)."""
    assert stat_in_deg("mean", -613.08) == pytest.approx(-0.1703)
    assert stat_in_deg("variance", 0.1379 * 3600**2) == pytest.approx(0.1379)


def test_report_has_table2_comparison_terms_and_verdict():
    text = render_markdown(_fit_json(), PROVENANCE, {"Figure 8": "azimuth_compensation.svg"})
    for stage in ("before", "eta_only"):
        for stat in ("mean", "variance", "max", "min"):
            assert f"{PAPER_TABLE2_DEG[stage][stat]:.4f}" in text
    assert "| mean (°) | -0.1703 | -0.1703 | -0.1674 | -0.1674 |" in text
    assert "| variance (arcsec²) | 1787184.00 | 637632.00 | 4.00 |" in text
    assert "| `a_zero` | 12.25 | 1.50 | arcsec |" in text
    assert "`c_fixed` at 0" in text
    assert "identifiable from this grid" in text
    assert "`a_zero` and `b_tilt`: correlation -0.9700" in text
    assert "The fit converged after 7 iterations." in text
    assert "SIMULATED <test>" in text  # provenance is quoted as code
    assert "![Figure 8](azimuth_compensation.svg)" in text


def test_report_says_not_converged_and_not_identifiable():
    text = render_markdown(_fit_json(converged=False, identifiable=False), PROVENANCE, {})
    assert "did NOT converge" in text and "maximum number of steps" in text
    assert "NOT identifiable" in text and "a_zero + b_tilt not separable" in text
    assert "No standard errors are reported" in text
    assert "fix b_tilt" in text
    assert strong_correlations(_fit_json(identifiable=False)) == []


def test_report_compares_with_truth_of_a_simulated_input():
    provenance = {**PROVENANCE, "truth_arcsec": {"a_zero": 10.0}}
    text = render_markdown(_fit_json(), provenance, {})
    assert "| `a_zero` | 12.25 | 1.50 | arcsec | 10.0 | 1.50 |" in text
    assert "| `b_tilt` | -3.50 | 2.50 | arcsec | 0.0 | -1.40 |" in text


def test_html_converter_renders_the_subset():
    md = (
        "# Title\n\nA **bold** word and `code <x>`.\n\n- one\n- two & three\n\n"
        "| a | b |\n|---|---|\n| 1 | 2 |\n\n```\nraw <b>\n```\n\n![Figure 1](fig_1.png)\n"
    )
    page = markdown_to_html(md)
    assert page.startswith("<!DOCTYPE html>")
    assert "<h1>Title</h1>" in page
    assert "<p>A <strong>bold</strong> word and <code>code &lt;x&gt;</code>.</p>" in page
    assert "<ul><li>one</li><li>two &amp; three</li></ul>" in page
    assert "<thead><tr><th>a</th><th>b</th></tr></thead>" in page
    assert "<tbody><tr><td>1</td><td>2</td></tr></tbody>" in page
    assert "<pre><code>raw &lt;b&gt;</code></pre>" in page
    assert '<img src="fig_1.png" alt="Figure 1">' in page


@pytest.mark.parametrize("src", ["javascript:alert(1)", "../secret.png", "/etc/passwd", "a b.png"])
def test_html_converter_escapes_and_refuses_unsafe_images(src):
    page = markdown_to_html(f"<script>alert(1)</script>\n\n![x]({src})\n")
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert "<img" not in page


def test_the_html_embeds_svg_figures_and_names_a_file_that_is_none(tmp_path):
    """An SVG figure is embedded as an image/svg+xml data URI (the one-file page), decoding
    to the file; a file named .svg that is not one is named, not shown."""
    plot_correlation(["a", "b"], [[1.0, 0.3], [0.3, 1.0]], tmp_path / "c.svg")
    (tmp_path / "fake.svg").write_text("<html><script>alert(1)</script></html>")
    page = markdown_to_html("![Correlation](c.svg)\n\n![Fake](fake.svg)\n", base_dir=tmp_path)
    (uri,) = re.findall(r'<img src="data:image/svg\+xml;base64,([^"]+)"', page)
    assert base64.b64decode(uri) == (tmp_path / "c.svg").read_bytes()
    assert "fake.svg is not a PNG, JPEG or SVG" in page and "alert" not in page


@pytest.fixture(scope="module")
def small_fit():
    """A paper-model fit of a small simulated grid (cheap: one compile)."""
    from isp_jax.data import parse_grid_spec

    grid = simulate_grid(
        truth_arcsec={"ac_zero_az": -30.0}, noise_arcsec=2.0, seed=5,
        poses=parse_grid_spec("-20:20:10,-20:10:10"),
    )  # fmt: skip
    problem = build_problem(grid, model="paper")
    return grid, fit(problem)


def test_write_fit_outputs_writes_everything_consistently(tmp_path, small_fit):
    grid, result = small_fit
    report = write_fit_outputs(tmp_path / "out", result, grid)
    out = tmp_path / "out"
    assert report == out / "report.md"
    names = {p.name for p in out.iterdir()}
    assert {"fit.json", "report.md", "report.html", "azimuth_compensation.svg",
            "residual_maps.svg", "correlation.svg"} <= names  # fmt: skip
    assert not [n for n in names if n.startswith(".")]  # no staging folder left
    fit_json = json.loads((out / "fit.json").read_text())
    assert fit_json["input"]["path"] == "simulated" and fit_json["input"]["n_poses"] == 20
    before = fit_json["residuals"]["az"]["before"]
    text = report.read_text()
    assert f"| variance ((°)²) | {stat_in_deg('variance', before['variance']):.4f} |" in text
    assert f"{before['mean']:.2f}" in text
    assert "<table>" in (out / "report.html").read_text()


def test_write_fit_outputs_leaves_nothing_when_it_fails(tmp_path, small_fit, monkeypatch):
    grid, result = small_fit

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("isp_jax.report.fit_report.markdown_to_html", broken)
    with pytest.raises(OSError, match="disk full"):
        write_fit_outputs(tmp_path / "out", result, grid)
    assert list(tmp_path.iterdir()) == []  # no folder, no staging sibling


def test_the_eta_only_variance_beside_the_papers_is_explained():
    from isp_jax.report.fit_report import _eta_only_note

    stages = {"eta_only": {"variance": 0.0002 * 3600.0**2, "unit": "arcsec"}}
    note = _eta_only_note(stages)
    assert "0.0002 (°)² here and 0.0492 (°)² in the paper" in note
    assert "0.22° RMS" in note and "paper_table2" in note
