"""A real report.html and the docs home page in headless Chromium: every image decodes,
nothing is logged as an error.

Chromium (Debian's ``chromium`` package; ``.ci/run`` installs it when it can) is
driven directly over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages ended by a NUL byte on file descriptors 3 and 4), so no driver
package is needed. ``$ISP_JAX_CHROMIUM`` names another binary. The tests skip,
saying why, when no browser is found.
"""

import json
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
# The flags that work offline as root (no sandbox, no background connections).
_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--remote-debugging-pipe", "--window-size=1000,800",
)  # fmt: skip
# Put the pipe ends on fds 3 (browser reads) and 4 (browser writes), then exec.
_EXEC_ON_FDS_3_4 = (
    "import os, sys; os.dup2(int(sys.argv[1]), 3); os.dup2(int(sys.argv[2]), 4); "
    "os.execv(sys.argv[3], sys.argv[3:])"
)
_IMAGES_JS = (
    "JSON.stringify({images: Array.from(document.images, i => ({complete: i.complete, "
    "width: i.naturalWidth, height: i.naturalHeight, src: i.src.slice(0, 40), "
    "tail: i.src.slice(-80)})), "
    "overflow: document.documentElement.scrollWidth - document.documentElement.clientWidth})"
)
# Every word of every table cell whose letters the browser laid out on more than one line
# (a number or a unit cut mid-word: "-815.<br>30", "arcs<br>ec").
_BROKEN_WORDS_JS = r"""JSON.stringify(Array.from(document.querySelectorAll('td,th')).flatMap(c => {
  const out = [], walk = document.createTreeWalker(c, NodeFilter.SHOW_TEXT);
  for (let node = walk.nextNode(); node; node = walk.nextNode()) {
    for (const m of node.data.matchAll(/\S+/g)) {
      const range = document.createRange();
      range.setStart(node, m.index); range.setEnd(node, m.index + m[0].length);
      const tops = new Set(Array.from(range.getClientRects(), r => Math.round(r.top)));
      if (tops.size > 1) out.push(m[0]);
    }
  }
  return out;
}))"""


def _chromium() -> str | None:
    named = os.environ.get("ISP_JAX_CHROMIUM")
    if named:
        return shutil.which(named)
    return next((p for p in map(shutil.which, _CANDIDATES) if p), None)


class _DevTools:
    """A minimal DevTools-protocol client over the browser's pipe."""

    def __init__(self, binary: str, profile: Path):
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        args = [sys.executable, "-c", _EXEC_ON_FDS_3_4, str(to_browser_r), str(from_browser_w)]
        self.proc = subprocess.Popen(
            [*args, binary, *_FLAGS, f"--user-data-dir={profile}", "about:blank"],
            pass_fds=(to_browser_r, from_browser_w),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._buffer, self._next_id, self.events = b"", 0, []

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._from_browser], [], [], max(left, 0.0))
            if not ready:
                raise TimeoutError("no answer from the browser")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise ConnectionError("the browser closed its pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, params=None, session: str | None = None, timeout=30.0):
        self._next_id += 1
        request = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            request["sessionId"] = session
        os.write(self._to_browser, json.dumps(request).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            message = self._read_message(deadline)
            if message.get("id") == self._next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]
            self.events.append(message)

    def wait_for(self, method: str, timeout=30.0) -> dict:
        deadline = time.monotonic() + timeout
        for event in self.events:
            if event.get("method") == method:
                return event
        while True:
            message = self._read_message(deadline)
            self.events.append(message)
            if message.get("method") == method:
                return message

    def drain(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        try:
            while True:
                self.events.append(self._read_message(deadline))
        except TimeoutError:
            pass

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5.0)
        except (TimeoutError, ConnectionError, OSError, RuntimeError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_browser)
        os.close(self._from_browser)


def _errors(events: list[dict]) -> list[str]:
    """Console errors and warnings, uncaught exceptions and error log entries."""
    out = []
    for event in events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.consoleAPICalled" and params["type"] in {
            "error",
            "warning",
            "assert",
        }:
            out.append(" ".join(str(a.get("value", a.get("description"))) for a in params["args"]))
        elif method == "Runtime.exceptionThrown":
            out.append(params["exceptionDetails"].get("text", "exception"))
        elif method == "Log.entryAdded" and params["entry"]["level"] in {"error", "warning"}:
            out.append(params["entry"]["text"])
    return out


def render(binary: str, page: Path, expression: str = _IMAGES_JS) -> tuple[dict, list[str]]:
    """Load ``page`` in a fresh headless browser: (the JSON value of ``expression``, by
    default its images and overflow; errors logged)."""
    with tempfile.TemporaryDirectory(prefix="isp-jax-chromium-") as profile:
        browser = _DevTools(binary, Path(profile))
        try:
            target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
                "sessionId"
            ]
            for domain in ("Runtime", "Log", "Page"):
                browser.call(f"{domain}.enable", session=session)
            browser.call("Page.navigate", {"url": page.resolve().as_uri()}, session=session)
            browser.wait_for("Page.loadEventFired")
            browser.drain(0.5)
            result = browser.call(
                "Runtime.evaluate", {"expression": expression, "returnByValue": True},
                session=session,
            )  # fmt: skip
            state = json.loads(result["result"]["value"])
            return state, _errors(browser.events)
        finally:
            browser.close()


_NO_BROWSER = (
    "no Chromium binary found (looked for $ISP_JAX_CHROMIUM, then "
    f"{', '.join(_CANDIDATES)} on PATH); install Debian's package: apt-get install chromium"
)
pytestmark = [pytest.mark.slow, pytest.mark.skipif(_chromium() is None, reason=_NO_BROWSER)]


@pytest.fixture(scope="module")
def chromium():
    return _chromium()


def test_the_checker_sees_a_broken_image_and_a_console_error(chromium, tmp_path):
    """The control: a page with a missing image and a script error must fail both checks."""
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><body><img src="missing.png" alt="x">'
        "<script>console.error('boom')</script></body></html>"
    )
    state, errors = render(chromium, page)
    assert [img["width"] for img in state["images"]] == [0]
    assert any("boom" in e for e in errors)
    assert any("missing.png" in e or "ERR_FILE_NOT_FOUND" in e for e in errors), errors


def test_fit_report_renders_in_chromium_with_every_image_decoded(chromium, tmp_path):
    out = tmp_path / "fit"
    subprocess.run(
        [sys.executable, "-m", "isp_jax", "fit", "--out", str(out)],
        check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    figures = sorted([*out.glob("*.png"), *out.glob("*.svg")])
    # The report must not need its folder: render a copy of the HTML alone.
    alone = tmp_path / "mailed"
    alone.mkdir()
    shutil.copy(out / "report.html", alone / "report.html")
    state, errors = render(chromium, alone / "report.html")
    assert errors == []
    assert len(state["images"]) == len(figures) >= 4
    assert not [f for f in figures if f.suffix != ".svg"]  # a grid's maps too
    for img in state["images"]:
        assert img["src"].startswith("data:image/svg+xml;base64,"), img["src"][:40]
    for img in state["images"]:
        assert img["complete"] and img["width"] > 300 and img["height"] > 200, img
    assert state["overflow"] <= 0  # long provenance lines wrap: no horizontal scrolling
    broken, _ = render(chromium, alone / "report.html", _BROKEN_WORDS_JS)
    assert broken == []  # no number, unit or header of a table cut mid-word


def test_the_word_checker_sees_a_cell_cut_mid_word(chromium, tmp_path):
    """The control of the check above: a narrow cell that may break anywhere is caught."""
    page = tmp_path / "narrow.html"
    page.write_text(
        '<!DOCTYPE html><html><body><table><tr><td style="width:2em;overflow-wrap:anywhere">'
        "-815.30 arcsec</td></tr></table></body></html>"
    )
    broken, _ = render(chromium, page, _BROKEN_WORDS_JS)
    assert "-815.30" in broken or "arcsec" in broken


def _docs_home(tmp_path: Path) -> Path:
    """The documentation site's home page, built by mkdocs from docs/index.md and the
    figures it shows (the theme of mkdocs.yml, no plugins: the page needs none)."""
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent))
    if mkdocs is None:
        pytest.skip('mkdocs is not installed: pip install -e ".[docs]" (make docs does)')
    root = Path(__file__).resolve().parents[1]
    docs = tmp_path / "docs"
    docs.mkdir()
    shutil.copy(root / "docs" / "index.md", docs / "index.md")
    shutil.copytree(root / "docs" / "figures", docs / "figures")
    config = tmp_path / "mkdocs.yml"
    config.write_text(
        "site_name: isp_jax\ndocs_dir: docs\ntheme:\n  name: material\n  font: false\n"
        "markdown_extensions: [attr_list, md_in_html]\n"
    )
    subprocess.run([mkdocs, "build", "-q", "-f", str(config), "-d", str(tmp_path / "site")],
                   check=True, capture_output=True, text=True, timeout=300,
                   env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})  # fmt: skip
    return tmp_path / "site" / "index.html"


def test_docs_home_page_shows_its_figures(chromium, tmp_path):
    root = Path(__file__).resolve().parents[1]
    shown = re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", (root / "docs" / "index.md").read_text())
    assert shown, "the home page shows no figure"
    state, errors = render(chromium, _docs_home(tmp_path))
    figures = [img for img in state["images"] if "/figures/" in img["tail"]]
    assert len(figures) == len(shown), state["images"]
    for img in figures:
        assert img["complete"] and img["width"] > 300 and img["height"] > 200, img
    broken = [img for img in state["images"] if img["complete"] and img["width"] == 0]
    assert not broken, broken
    assert not [e for e in errors if "figures/" in e or "ERR_FILE_NOT_FOUND" in e], errors


def test_a_pointing_reports_svg_figures_show_in_chromium(chromium, tmp_path):
    """A pointing fit's report (every figure SVG) in the browser: each image decodes at its
    size, from an image/svg+xml data URI, with nothing logged."""
    out = tmp_path / "fit"
    subprocess.run(
        [sys.executable, "-m", "isp_jax", "fit", "tests/data/auxtel_20220406.dat", "--out",
         str(out)], check=True, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    svgs = sorted(out.glob("*.svg"))
    assert len(svgs) == 5 and not list(out.glob("*.png"))
    state, errors = render(chromium, out / "report.html")
    assert errors == []
    assert len(state["images"]) == len(svgs)
    for img in state["images"]:
        assert img["src"].startswith("data:image/svg+xml;base64,"), img["src"]
        assert img["complete"] and img["width"] > 500 and img["height"] > 300, img


# Every text of every inline <svg> that runs off its figure or overlaps another text (two
# rotated tick labels excepted: their boxes overlap while the words do not).
_SVG_TEXTS_JS = r"""JSON.stringify(Array.from(document.querySelectorAll('svg')).flatMap(svg => {
  const box = svg.getBoundingClientRect(), out = [];
  const texts = Array.from(svg.querySelectorAll('text'), t => ({s: t.textContent,
    rot: t.hasAttribute('transform'), r: t.getBoundingClientRect()}));
  for (const a of texts) {
    if (a.r.left < box.left - 0.5 || a.r.top < box.top - 0.5 || a.r.right > box.right + 0.5
        || a.r.bottom > box.bottom + 0.5) out.push(`${svg.id}: ${a.s} runs off`);
  }
  texts.forEach((a, i) => texts.slice(i + 1).forEach(b => {
    const overlap = Math.min(a.r.right, b.r.right) - Math.max(a.r.left, b.r.left) > 1
      && Math.min(a.r.bottom, b.r.bottom) - Math.max(a.r.top, b.r.top) > 1;
    if (overlap && !(a.rot && b.rot)) out.push(`${svg.id}: ${a.s} overlaps ${b.s}`);
  }));
  return out.length ? out : (texts.length > 5 ? [] : [`${svg.id}: only ${texts.length} texts`]);
}))"""


def _grid_cases(np) -> dict:
    """A grid's figures: one to three panels, degrees and arcsec, values 1e-7 to 1e4,
    unmeasured poses, a long title (drawn by :func:`_svg_cases`)."""
    from isp_jax.report import plot_grid

    omega, alpha = (
        np.tile(np.arange(-20.0, 21.0, 5.0), 7),
        np.repeat(np.arange(-20.0, 11.0, 5.0), 9),
    )
    err = 0.01 * omega * alpha
    missing = np.where(np.isin(np.arange(63), [3, 20, 40]), np.nan, err)
    three = {
        "before compensation": (1500 * err, "arcsec"),
        "after η-only (eq. 34)": (missing, "arcsec"),
        "after the full fit (kinematic model)": (1e-3 * err, "arcsec"),
    }
    mixed = {
        "before compensation": (err, "°"),
        "after η-only (eq. 34)": (err, "°"),
        "after the full fit (kinematic model)": (3.6 * err, "arcsec"),
    }
    return {
        "azimuth_three_arcsec": lambda p: plot_grid.plot_azimuth_compensation(
            omega, alpha, three, p),
        "azimuth_degrees_and_arcsec": lambda p: plot_grid.plot_azimuth_compensation(
            omega, alpha, mixed, p),
        "azimuth_one_panel": lambda p: plot_grid.plot_azimuth_compensation(
            omega, alpha, {"before": (missing, "°")}, p),
        "azimuth_tiny": lambda p: plot_grid.plot_azimuth_compensation(
            omega, alpha, {"a title as wide as the panel is": (1e-7 * err, "°"),
                           "after": (1e-7 * err, "°")}, p),
        "maps_one_missing": lambda p: plot_grid.plot_residual_maps(
            omega, alpha, {"az": missing}, p,
            what="readout minus the ideal gimbal (no correction)"),
        "maps_two_wide": lambda p: plot_grid.plot_residual_maps(
            omega, alpha, {"az": 1234.5 * missing, "el": -0.0123 * err}, p),
        "maps_custom_setup": lambda p: plot_grid.plot_residual_maps(
            omega, alpha, {"az": err}, p, labels=("a_long_yaw_command_name command (°)",
                                                   "pitch command (°)")),
    }  # fmt: skip


def _svg_cases(folder: Path) -> dict[str, Path]:
    """The SVG figures with long names and wide numbers (as test_figures_layout's cases)."""
    import numpy as np

    from isp_jax.report import plot_model, plot_pointing

    az, el = np.linspace(0.1, 6.2, 40), np.radians(np.linspace(20.0, 80.0, 40))
    names = ("turntable_az_zero", "turntable_az_tilt_x", "platform_el_tilt_z", "mount_x",
             "mirror_collim_x", "ac_zero_az", "IA", "IE", "CA", "NPAE", "AN", "AW", "TF",
             "TX")  # fmt: skip
    corr = np.corrcoef(np.random.default_rng(1).normal(size=(14, 42)))
    first, second = np.linspace(-170.0, 170.0, 41), np.linspace(5.0, 85.0, 21)
    top = {"half_width95_arcsec": 4321.0, "mount_azimuth_deg": 170.0, "el_deg": 85.0}
    env = SimpleNamespace(names=("mount_azimuth", "el"), first_deg=first, second_deg=second,
                          half_width95={"az": 4321.0 * np.ones((21, 41)),
                                        "el": 1e-3 * np.ones((21, 41))},
                          largest={"az": top, "el": top})  # fmt: skip
    draw = {
        "residuals_large": lambda p: plot_pointing.plot_residuals_vs_axes(
            az, el, -12345.6 * np.sin(az), 9876.5 * el, p),
        "residuals_equatorial_small": lambda p: plot_pointing.plot_residuals_vs_axes(
            az - np.pi, el, 1e-4 * np.sin(az), -1e-4 * el, p, labels=("hour angle", "declination")),
        "histogram_large": lambda p: plot_pointing.plot_residual_histogram(
            -12345.6 * np.sin(az), 9876.5 * el, p),
        "sky": lambda p: plot_pointing.plot_sky_residuals(
            az, el, {"before the fit (raw offsets)": (3e3 * el, el), "after": (el, -el)}, p),
        "correlation_long_names": lambda p: plot_model.plot_correlation(names, corr, p),
        "correlation_two": lambda p: plot_model.plot_correlation(("a", "b"), np.eye(2), p),
        "envelope": lambda p: plot_model.plot_envelope_maps(env, p, measured=(first[::2], second)),
        **_grid_cases(np),
    }  # fmt: skip
    return {name: f(folder / f"{name}.svg") for name, f in draw.items()}


def test_no_text_of_an_svg_figure_runs_off_it_or_overlaps_another(chromium, tmp_path):
    """The SVG figures' layout as a browser lays out their text (the generic sans-serif
    font it has): inside the figure, clear of each other, for long term names and
    numbers from 1e-4 to 1e4 arcsec."""
    page = tmp_path / "figures.html"
    inline = [path.read_text(encoding="utf-8").replace("<svg ", f'<svg id="{name}" ', 1)
              for name, path in _svg_cases(tmp_path).items()]  # fmt: skip
    page.write_text("<!DOCTYPE html><html><body>" + "".join(inline) + "</body></html>")
    problems, errors = render(chromium, page, _SVG_TEXTS_JS)
    assert errors == [] and problems == []


def test_the_svg_text_check_sees_a_text_off_the_figure_and_an_overlap(chromium, tmp_path):
    """The control of the check above."""
    page = tmp_path / "bad.html"
    page.write_text('<!DOCTYPE html><html><body><svg id="bad" width="200" height="100">'
                    + "".join(f'<text x="{x}" y="50">label {k}</text>'
                              for k, x in enumerate((10, 14, 60, 100, 150, 190)))
                    + "</svg></body></html>")  # fmt: skip
    problems, _ = render(chromium, page, _SVG_TEXTS_JS)
    assert "bad: label 5 runs off" in problems and "bad: label 0 overlaps label 1" in problems
