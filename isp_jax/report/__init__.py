"""Reports of fits: figures (matplotlib, Agg) and the Markdown/HTML fit report."""

from isp_jax.report.fit_report import (
    PAPER_TABLE2_DEG,
    render_fit_folder,
    render_markdown,
    write_fit_report,
)
from isp_jax.report.html import markdown_to_html

__all__ = [
    "PAPER_TABLE2_DEG",
    "markdown_to_html",
    "render_fit_folder",
    "render_markdown",
    "write_fit_report",
]
