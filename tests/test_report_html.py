"""report.html travels as one file: figures embedded as data URIs, long lines wrapped."""

import base64
import io
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import isp_jax as ij  # noqa: E402
from isp_jax.data import parse_grid_spec  # noqa: E402
from isp_jax.report import markdown_to_html  # noqa: E402
from isp_jax.workflows.fit import CalibrationResult  # noqa: E402


def write_fit_outputs(out, result, source):
    """The result folder of the fit ``result`` of ``source``, as the fit workflow writes it."""
    return CalibrationResult.of_fit(result, source).write(out) / "report.md"


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class _Refs(HTMLParser):
    """Every tag and every attribute value that could load something."""

    def __init__(self):
        super().__init__()
        self.tags, self.images, self.refs = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs)
        self.refs += [v for k, v in attrs.items() if k in {"src", "href", "srcset", "data"}]


def _parse(page: str) -> _Refs:
    refs = _Refs()
    refs.feed(page)
    return refs


def _figure(path, width_px=(640, 480), color="tab:blue"):
    fig, ax = plt.subplots(figsize=(width_px[0] / 100, width_px[1] / 100), dpi=100)
    ax.plot([0, 1, 2], [2, 0, 1], color=color)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _decoded(src: str) -> bytes:
    prefix = "data:image/png;base64,"
    assert src.startswith(prefix), src[:40]
    return base64.b64decode(src[len(prefix) :], validate=True)


def test_images_are_embedded_as_png_data_uris_that_decode(tmp_path):
    _figure(tmp_path / "a.png")
    (tmp_path / "sub").mkdir()
    _figure(tmp_path / "sub" / "b.png", (300, 200), "tab:red")
    md = "# R\n\n![First figure](a.png)\n\n![Second figure](sub/b.png)\n"
    page = markdown_to_html(md, base_dir=tmp_path)
    refs = _parse(page)
    assert len(refs.images) == 2
    expected = [("a.png", (480, 640)), ("sub/b.png", (200, 300))]
    for img, (name, shape) in zip(refs.images, expected, strict=True):
        raw = _decoded(img["src"])
        assert raw.startswith(PNG_SIGNATURE)
        assert raw == (tmp_path / name).read_bytes()
        assert mpimg.imread(io.BytesIO(raw), format="png").shape[:2] == shape
    assert 'src="' not in page.replace('src="data:image/png;base64,', "")
    assert all(ref.startswith("data:image/png;base64,") for ref in refs.refs)
    assert not {"link", "script", "iframe", "object"} & set(refs.tags)


def test_the_page_may_load_nothing_but_embedded_images(tmp_path):
    page = markdown_to_html("x\n", base_dir=tmp_path)
    policy = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', page).group(1)
    assert "default-src 'none'" in policy and "img-src data:" in policy


def test_a_missing_or_non_image_file_is_named_not_linked(tmp_path):
    (tmp_path / "notes.png").write_text("not an image")
    md = "![Missing](gone.png)\n\n![Fake](notes.png)\n"
    page = markdown_to_html(md, base_dir=tmp_path)
    assert "<img" not in page
    assert "gone.png" in page and "notes.png" in page and "not a PNG, JPEG or SVG" in page


@pytest.mark.parametrize("src", ["../secret.png", "/etc/passwd", "javascript:alert(1)"])
def test_unsafe_paths_are_not_read_even_with_a_base_dir(tmp_path, src):
    inner = tmp_path / "inner"
    inner.mkdir()
    _figure(tmp_path / "secret.png")
    page = markdown_to_html(f"![x]({src})\n", base_dir=inner)
    assert "<img" not in page and "base64" not in page


def test_long_lines_wrap_instead_of_being_cut(tmp_path):
    long_line = "simulated: truth_arcsec=" + ",".join(f'"term_{k}": {k}.0' for k in range(80))
    page = markdown_to_html(f"```\n{long_line}\n```\n\n`{long_line}`\n", base_dir=tmp_path)
    assert long_line.replace('"', "&quot;") in page  # not truncated
    css = re.search(r"<style>(.*)</style>", page, re.S).group(1)
    rules = dict(re.findall(r"([^{}]+)\{([^}]*)\}", css))
    assert "white-space:pre-wrap" in rules["pre"] and "overflow-wrap:anywhere" in rules["pre"]
    assert "overflow-x:auto" not in rules["pre"]
    assert "overflow-wrap:anywhere" in rules["code"]
    assert "overflow-wrap:anywhere" in rules["p,li,figcaption"]
    # a table's numbers and headers never break mid-word (the table scrolls instead)
    assert "overflow-wrap:normal" in rules["td,th,td code,th code"]


def test_write_fit_outputs_writes_a_self_contained_report(tmp_path):
    grid = ij.simulate_grid(
        truth_arcsec={"ac_zero_az": -30.0}, noise_arcsec=2.0, seed=5,
        poses=parse_grid_spec("-20:20:10,-20:10:10"),
    )  # fmt: skip
    result = ij.fit(ij.build_problem(grid, model="paper"))
    out = tmp_path / "out"
    write_fit_outputs(out, result, grid)
    page = (out / "report.html").read_text()
    refs = _parse(page)
    svgs = sorted(p.name for p in out.glob("*.svg"))
    assert not list(out.glob("*.png")) and len(refs.images) == len(svgs) >= 4
    prefix = "data:image/svg+xml;base64,"
    assert all(img["src"].startswith(prefix) for img in refs.images)
    embedded = {base64.b64decode(img["src"][len(prefix) :], validate=True) for img in refs.images}
    assert embedded == {(out / name).read_bytes() for name in svgs}
    for raw in embedded:
        root = ET.fromstring(raw)
        assert float(root.get("width")) > 300 and float(root.get("height")) > 200
    assert all(ref.startswith("data:") for ref in refs.refs)


def test_posterior_report_html_embeds_its_figures(tmp_path):
    import jax.numpy as jnp

    from isp_jax.bayes.predictive import predictive_band
    from isp_jax.report.posterior_report import write_posterior_report

    rng = np.random.default_rng(3)
    x = np.linspace(-1.0, 1.0, 24)
    data = {"x": jnp.asarray(x), "y": jnp.asarray(3.0 * x + rng.normal(0.0, 1.0, 24)),
            "sigma": jnp.ones(24), "mask": jnp.ones(24)}  # fmt: skip
    problem = ij.Problem(
        names=("slope",), units=("arcsec",), residual_fn=lambda th, d: d["y"] - th[0] * d["x"],
        data=data, channels=np.array(["az"] * 24), theta0=jnp.array([3.0]), model="line",
    )  # fmt: skip
    posterior = ij.sample(problem, start=np.array([3.0]), walkers=8, steps=300, burn=100, seed=1)
    files = write_posterior_report(posterior, tmp_path, predictive=predictive_band(posterior))
    refs = _parse(files["report.html"].read_text())
    pngs = {p.read_bytes() for p in tmp_path.glob("*.png")}
    assert len(refs.images) == len(pngs) == 3
    assert {_decoded(img["src"]) for img in refs.images} == pngs
    assert all(ref.startswith("data:") for ref in refs.refs)
