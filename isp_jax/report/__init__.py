"""Reports of fits: figures (matplotlib, Agg) and the Markdown/HTML fit report."""

from isp_jax.report.fit_report import (
    PAPER_TABLE2_DEG,
    input_provenance,
    render_markdown,
    write_fit_outputs,
    write_fit_report,
)
from isp_jax.report.html import markdown_to_html

__all__ = [
    "PAPER_TABLE2_DEG",
    "input_provenance",
    "markdown_to_html",
    "render_markdown",
    "write_fit_outputs",
    "write_fit_report",
]
