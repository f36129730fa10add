"""A small, safe Markdown -> HTML converter for the subset the reports emit.

Headings, paragraphs, pipe tables, fenced code, images and inline code/bold.
All text is HTML-escaped and image sources must be plain relative file names,
so a report built from a user's file cannot inject markup. (The ``markdown``
package would do more, but is not a dependency.)

Given ``base_dir``, the page is self-contained: each image (PNG, JPEG or SVG) is read
from ``base_dir`` and embedded as a base64 ``data:`` URI (an SVG inside an ``<img>``
runs no script and loads nothing), so the one HTML file can be mailed or moved. A
Content-Security-Policy allows nothing but inline styles and ``data:`` images, and long
lines (provenance, code, term names) wrap instead of being cut off.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

__all__ = ["markdown_to_html"]


_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")
_SAFE_SRC = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-/]*$")
_CSS = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
    "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;"
    "padding:0.2em 0.6em;text-align:right}td:first-child,th:first-child{text-align:left}"
    "pre{background:#f4f4f4;padding:0.6em;white-space:pre-wrap;overflow-wrap:anywhere}"
    "img{max-width:100%;height:auto}code{background:#f4f4f4;overflow-wrap:anywhere}"
    "p,li,figcaption{overflow-wrap:anywhere}"
    # A table is sized to its cells' whole words (a number or a unit is never cut); one
    # wider than the page scrolls in its own box instead of the page.
    ".table{overflow-x:auto}td,th,td code,th code{overflow-wrap:normal}"
)
# Only inline styles and embedded images: a report that tried to fetch anything
# (a script, a font, a linked file) would show it as a console error.
_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
_IMAGE_TYPES = {b"\x89PNG\r\n\x1a\n": "image/png", b"\xff\xd8\xff": "image/jpeg",
                b"<svg ": "image/svg+xml"}  # fmt: skip


def _inline(text: str) -> str:
    """Escape ``text`` and render its inline code spans and bold (``**``)."""
    parts = text.split("`")
    out = []
    for k, part in enumerate(parts):
        escaped = html.escape(part, quote=True)
        if k % 2 == 1 and k < len(parts) - 1:
            out.append(f"<code>{escaped}</code>")
        else:
            prefix = "`" if k % 2 == 1 else ""
            out.append(prefix + re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", escaped))
    return "".join(out)


def _table_html(rows: list[str]) -> str:
    def cells(line):
        return [c.strip() for c in line.strip().strip("|").split("|")]

    head = "".join(f"<th>{_inline(c)}</th>" for c in cells(rows[0]))
    body = "".join(
        "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in cells(r)) + "</tr>" for r in rows[2:]
    )
    table = f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
    return f'<div class="table">{table}</div>'


def _data_uri(path: Path) -> str | None:
    """``data:<type>;base64,...`` of a PNG, JPEG or SVG file; ``None`` if absent or another
    type (an SVG: a file starting with its root element, as :mod:`isp_jax.report.svg`
    writes them)."""
    if not path.is_file():
        return None
    raw = path.read_bytes()
    for signature, mime in _IMAGE_TYPES.items():
        if raw.startswith(signature):
            return f"data:{mime};base64,{base64.b64encode(raw).decode('ascii')}"
    return None


def _image_html(line: str, base_dir: Path | None) -> str:
    alt, src = _IMAGE.match(line).groups()
    if not _SAFE_SRC.match(src) or ".." in src:
        return f"<p>{_inline(alt)} (image not shown: unsafe path)</p>"
    if base_dir is not None:
        uri = _data_uri(base_dir / src)
        if uri is None:
            return (
                f"<p>{_inline(alt)} (image not shown: {_inline(src)} is not a PNG, JPEG or SVG)</p>"
            )
        src = uri
    alt_e, src_e = html.escape(alt, quote=True), html.escape(src, quote=True)
    return f'<figure><img src="{src_e}" alt="{alt_e}"><figcaption>{alt_e}</figcaption></figure>'


def _take_while(lines: list[str], i: int, keep) -> tuple[list[str], int]:
    start = i
    while i < len(lines) and keep(lines[i]):
        i += 1
    return lines[start:i], i


def _block(lines: list[str], i: int, base_dir: Path | None) -> tuple[str, int]:
    """The HTML of the block starting at ``lines[i]`` and the index after it."""
    line = lines[i]
    if line.startswith("```"):
        body, j = _take_while(lines, i + 1, lambda s: not s.startswith("```"))
        return f"<pre><code>{html.escape(chr(10).join(body))}</code></pre>", j + 1
    heading = re.match(r"^(#{1,6}) (.*)$", line)
    if heading:
        level = len(heading.group(1))
        return f"<h{level}>{_inline(heading.group(2))}</h{level}>", i + 1
    if _IMAGE.match(line.strip()):
        return _image_html(line.strip(), base_dir), i + 1
    if line.startswith("|"):
        rows, j = _take_while(lines, i, lambda s: s.startswith("|"))
        return _table_html(rows), j
    if line.startswith("- "):
        items, j = _take_while(lines, i, lambda s: s.startswith("- "))
        return "<ul>" + "".join(f"<li>{_inline(s[2:])}</li>" for s in items) + "</ul>", j
    para, j = _take_while(lines, i, lambda s: s.strip() and not _starts_block(s))
    return f"<p>{_inline(' '.join(para))}</p>", j


def _starts_block(line: str) -> bool:
    return line.startswith(("```", "#", "|", "- ")) or bool(_IMAGE.match(line.strip()))


def markdown_to_html(markdown: str, *, title: str = "isp-jax fit report", base_dir=None) -> str:
    """A standalone HTML page of ``markdown`` (the subset :func:`render_markdown` writes).

    Supported: ATX headings, paragraphs, ``- `` lists, pipe tables, fenced code,
    images alone on a line (relative paths only), inline code and bold. All
    text is HTML-escaped; nothing from the input is passed through as markup.

    Args:
        markdown: the report's Markdown.
        title: the page title.
        base_dir: the folder the image paths are relative to. When given, every
            image is embedded as a base64 ``data:`` URI (PNG, JPEG or SVG; any other
            file is named, not shown) and a security policy lets the page
            load nothing else. When ``None``, images stay relative links and
            the page works only beside its figures.
    """
    base = None if base_dir is None else Path(base_dir)
    lines, body, i = markdown.splitlines(), [], 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        block, i = _block(lines, i, base)
        body.append(block)
    csp = "" if base is None else f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">'
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        + csp
        + '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n"
        + "\n".join(body)
        + "\n</body></html>\n"
    )
