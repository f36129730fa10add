"""Reading the SVG figures back (a plain module, not a test module): elements by class,
the panels' frames, and each panel's axes as the linear maps its tick labels define."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

SVG = "{http://www.w3.org/2000/svg}"


def parse(path) -> ET.Element:
    """The root ``<svg>`` of the file (raises on XML that does not parse)."""
    root = ET.parse(path).getroot()
    assert root.tag == f"{SVG}svg", root.tag
    return root


def elements(root, tag: str, cls: str | None = None) -> list[ET.Element]:
    """Every ``tag`` element (``circle``, ``rect``, ``polygon``, ``text``) of class ``cls``."""
    found = root.iter(f"{SVG}{tag}")
    return [e for e in found if cls is None or e.get("class") == cls]


def number(label: str) -> float:
    """A tick label's value (matplotlib's minus sign U+2212 read as ``-``)."""
    return float(label.replace("\u2212", "-"))


def frames(root) -> list[tuple[float, float, float, float]]:
    """Each panel's ``(left, top, right, bottom)`` px, in drawing order."""
    out = []
    for rect in elements(root, "rect", "frame"):
        x, y, w, h = (float(rect.get(k)) for k in ("x", "y", "width", "height"))
        out.append((x, y, x + w, y + h))
    return out


def axis_maps(root, frame) -> tuple[np.poly1d, np.poly1d]:
    """px -> data of the panel of ``frame``, x and y, from the tick labels drawn along its
    bottom and left edges (a shared y axis: the nearest labels to its left, its row's); a
    least-squares line through them, whose residual is checked."""
    left, top, right, bottom = frame

    def at(t, axis):
        return float(t.get(axis))

    xs = [(at(t, "x"), number(t.text)) for t in elements(root, "text", "xtick")
          if left - 1 <= at(t, "x") <= right + 1 and bottom < at(t, "y") < bottom + 30]  # fmt: skip
    left_of = [t for t in elements(root, "text", "ytick")
               if top - 1 <= at(t, "y") <= bottom + 1 and at(t, "x") < left]  # fmt: skip
    nearest = max((float(t.get("x")) for t in left_of), default=None)  # a shared axis: its row's
    ys = [(float(t.get("y")), number(t.text)) for t in left_of if float(t.get("x")) == nearest]
    maps = []
    for pairs in (xs, ys):
        assert len(pairs) >= 2, pairs
        px, value = np.array(pairs).T
        line = np.poly1d(np.polyfit(px, value, 1))
        np.testing.assert_allclose(line(px), value, atol=0.02 * abs(line[1]) + 1e-12)
        maps.append(line)
    return maps[0], maps[1]


def centres(root, cls: str) -> np.ndarray:
    """``(n, 2)`` px centres of the circles of class ``cls``."""
    found = elements(root, "circle", cls)
    return np.array([(float(c.get("cx")), float(c.get("cy"))) for c in found]).reshape(-1, 2)


def inside(points: np.ndarray, frame) -> np.ndarray:
    left, top, right, bottom = frame
    keep = (points[:, 0] >= left) & (points[:, 0] <= right)
    return points[keep & (points[:, 1] >= top) & (points[:, 1] <= bottom)]


def metadata(root) -> dict[str, str]:
    """The figure's metadata entries, key -> text."""
    ns = "{urn:isp-jax:figure}"
    return {e.get("key"): e.text or "" for e in root.iter(f"{ns}entry")}


def squares(root, cls: str = "pose") -> tuple[np.ndarray, list[str]]:
    """``(n, 2)`` px centres of the rects of class ``cls`` and their fills."""
    found = elements(root, "rect", cls)
    xy = [(float(r.get("x")) + 0.5 * float(r.get("width")),
           float(r.get("y")) + 0.5 * float(r.get("height"))) for r in found]  # fmt: skip
    return np.array(xy).reshape(-1, 2), [r.get("fill") for r in found]


def crosses(root) -> np.ndarray:
    """``(n, 2)`` px centres of the crosses (``path`` of class ``missing``)."""
    out = []
    for p in elements(root, "path", "missing"):
        xy = np.array([float(v) for v in p.get("d").replace("M", " ").replace("L", " ").split()])
        out.append(xy.reshape(-1, 2).mean(axis=0))
    return np.array(out).reshape(-1, 2)
