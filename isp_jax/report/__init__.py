"""Reports of fits: figures (a fit's SVG, :mod:`isp_jax.report.svg`; matplotlib PNG for
the other commands) and the Markdown/HTML fit report.

The names are loaded on first use (PEP 562), so that importing a module of this package,
such as :mod:`isp_jax.report.svg`, does not import the fit report and, with it, what the
fit report imports.
"""

from isp_jax._lazy import lazy_exports

_LAZY = {
    "PAPER_TABLE2_DEG": "isp_jax.report.fit_report",
    "render_fit_folder": "isp_jax.report.fit_report",
    "render_markdown": "isp_jax.report.fit_report",
    "write_fit_report": "isp_jax.report.fit_report",
    "markdown_to_html": "isp_jax.report.html",
}

__all__ = [
    "PAPER_TABLE2_DEG",
    "markdown_to_html",
    "render_fit_folder",
    "render_markdown",
    "write_fit_report",
]

__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
