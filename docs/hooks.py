"""mkdocs hooks: the API page, the tutorial pages, and the environment the guides run in.

- The reference lists the public names as ``isp_jax`` exports them (most are loaded
  lazily), each documented from the module that defines it at build time, so the
  page follows the code when a definition moves; then the names of the two public
  sub-namespaces ``isp_jax.apply`` and ``isp_jax.design``.
- Each notebook ``notebooks/NN_name.ipynb`` becomes the page ``tutorials/NN_name.md``
  with its stored outputs (text, tables, figures embedded as PNG), and the notebook
  itself is published beside it for download. The notebooks are stored executed
  (``notebooks/make_notebooks.py`` runs them); a notebook with a code cell that was
  not run, or that stored an error, fails the build.
- The guides' shell blocks call ``isp-jax``: the interpreter's ``bin`` folder is put
  first on ``PATH``, and JAX's persistent compilation cache is turned on (in
  :func:`isp_jax.runtime.persistent.cache_folder`, which follows ``XDG_CACHE_HOME``).
- The guides' temporary files (``tempfile``, in the build process and in the shell
  blocks) go to ``out/docs-tmp`` of the checkout, removed after the build: nothing is
  left in the system's temporary folder.
- The build shows its progress (pages built, the time left) on standard error when that
  is a terminal (:func:`isp_jax._progress.progress`): executing the guides takes minutes.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

from mkdocs.structure.files import File

API_PAGE = "api.md"
MARKER = "<!-- the public names -->"
# first package below isp_jax -> section title, in page order
SECTIONS = {
    "algebra": "Quaternions and octonions",
    "rotation": "Decompositions of a rotation",
    "models": "Models: η, kinematic chains, error terms",
    "kinds": "Models: η, kinematic chains, error terms",
    "data": "Measured grids",
    "simulate": "Measured grids",
    "pointing": "Telescope pointing runs",
    "io": "Telescope pointing runs",
    "selection": "Telescope pointing runs",
    "units": "Units",
    "problem": "Problems",
    "build": "Problems",
    "fit": "Least squares",
    "fit_batch": "Least squares",
    "fitting": "Least squares",
    "workflows": "The workflow of isp-jax fit",
    "bayes": "Bayesian uncertainty",
    "apply": "Using a calibration",
    "sweep": "Sweeps",
    "errors": "Errors",
}
# public sub-namespaces documented after the package's own names: module -> title
SUBPACKAGES = {
    "isp_jax.apply": "isp_jax.apply: saved models, prediction, correction, residuals",
    "isp_jax.design": "isp_jax.design: calibration plans",
}
ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
TUTORIALS = "tutorials"
#: the build's temporary folder (module docstring)
TMP = ROOT / "out" / "docs-tmp"


# Sphinx roles in docstrings (:class:`~isp_jax.Problem`) as they render in Markdown
_ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc|obj):<code>(~?)([^<]+)</code>")


def on_config(config):
    """Turn on JAX's persistent compilation cache (as the CLI does), so rebuilds are quick."""
    import jax

    os.environ.setdefault("MPLBACKEND", "Agg")  # the guides draw figures, no screen
    bin_dir = str(Path(sys.executable).parent)  # isp-jax of this interpreter, for sh blocks
    os.environ["PATH"] = os.pathsep.join([bin_dir, os.environ.get("PATH", "")])
    from isp_jax.runtime.persistent import cache_folder

    TMP.mkdir(parents=True, exist_ok=True)
    os.environ["TMPDIR"] = str(TMP)  # the shell blocks' and this process's temporary files
    tempfile.tempdir = None  # tempfile reads TMPDIR again
    folder = cache_folder()
    if folder is not None:
        jax.config.update("jax_compilation_cache_dir", str(folder))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return config


def _api_markdown() -> str:
    import isp_jax

    documented: dict[str, list[str]] = {}
    constants = []
    for name in isp_jax.__all__:
        obj = getattr(isp_jax, name)
        module = getattr(obj, "__module__", None) if callable(obj) else None
        if module is None or not module.startswith("isp_jax"):
            constants.append((name, obj))
            continue
        section = SECTIONS.get(module.split(".")[1], "Other")
        documented.setdefault(section, []).append(f"::: {module}.{name}")
    order = list(dict.fromkeys([*SECTIONS.values(), "Other"]))
    lines = []
    for section in order:
        if section in documented:
            lines += [f"## {section}", "", *(f"{d}\n" for d in documented[section])]
    lines += ["## Constants", "", "| name | value |", "|---|---|"]
    for name, obj in constants:
        value = sorted(obj) if isinstance(obj, dict) else obj
        lines.append(f"| `ij.{name}` | `{value!r}` |")
    lines.append("")
    for package, title in SUBPACKAGES.items():
        lines += [f"## {title}", ""]
        module = __import__(package, fromlist=["__all__"])
        for name in module.__all__:
            obj = getattr(module, name)
            where = getattr(obj, "__module__", None) if callable(obj) else None
            if where is None:  # a constant: documented where it is defined
                where = module._LAZY[name]
            lines.append(f"::: {where}.{name}\n")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- tutorial notebooks


def _notebooks() -> list[Path]:
    return sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))


def _text(value) -> str:
    return "".join(value) if isinstance(value, list) else value


def _fence(text: str, lang: str = "text") -> str:
    ticks = "```"
    while ticks in text:
        ticks += "`"
    return f"{ticks}{lang}\n{text.rstrip()}\n{ticks}\n"


def _output(out: dict, where: str) -> str:
    kind = out["output_type"]
    if kind == "error":
        raise ValueError(f"{where} stored an error: {out.get('ename')}: {out.get('evalue')}")
    if kind == "stream":
        if out.get("name") == "stderr":
            return ""  # warnings and progress bars: not part of the tutorial
        return _fence(_text(out["text"]))
    data = out.get("data", {})
    if "image/png" in data:
        png = _text(data["image/png"]).replace("\n", "")
        base64.b64decode(png, validate=True)
        alt = html.escape(_text(data.get("text/plain", "figure")), quote=True)
        return f'<img class="nb-figure" alt="{alt}" src="data:image/png;base64,{png}">\n'
    if "text/html" in data:
        return f'<div class="nb-html" >\n{_text(data["text/html"])}\n</div>\n'
    if "text/plain" in data:
        return _fence(_text(data["text/plain"]))
    return ""


def notebook_markdown(path: Path) -> str:
    """The page of one executed notebook: its Markdown cells, its code and its outputs."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    parts = [
        f"[Download the notebook]({path.name}) (stored executed; "
        "`notebooks/make_notebooks.py` regenerates it)\n{: .nb-download }\n"
    ]
    count = 0
    for number, cell in enumerate(nb["cells"], start=1):
        source = _text(cell["source"])
        if cell["cell_type"] == "markdown":
            parts.append(source + "\n")
            continue
        if cell["cell_type"] != "code" or not source.strip():
            continue
        count += 1
        where = f"{path.name}, cell {number}"
        if cell.get("execution_count") != count:
            raise ValueError(f"{where} is not executed in order: run make_notebooks.py")
        parts.append(_fence(source, "python"))
        parts += [_output(out, where) for out in cell.get("outputs", [])]
    return "\n".join(p for p in parts if p)


def on_files(files, config):
    """Add each notebook as a page of ``tutorials/`` and as a download beside it."""
    for path in _notebooks():
        md = f"{TUTORIALS}/{path.stem}.md"
        files.append(File.generated(config, md, content=notebook_markdown(path)))
        files.append(File.generated(config, f"{TUTORIALS}/{path.name}", content=path.read_bytes()))
    from isp_jax._progress import progress

    _BAR[:] = [progress(total=len(files.documentation_pages()), desc="docs: pages built",
                        unit="page")]  # fmt: skip
    return files


#: the build's progress bar (a stand-in that draws nothing off a terminal)
_BAR: list = []


def on_post_build(config):
    shutil.rmtree(TMP, ignore_errors=True)
    for bar in _BAR:
        bar.close()
    _BAR.clear()


def on_page_markdown(markdown, page, config, files):
    if page.file.src_uri != API_PAGE:
        return markdown
    return markdown.replace(MARKER, _api_markdown())


def on_page_content(html, page, config, files):
    """Render the docstrings' Sphinx roles as code (``~`` keeps the last name only); one
    more page built (the guides' code ran while its Markdown was converted)."""
    for bar in _BAR:
        bar.update(1)
    return _ROLE.sub(lambda m: f"<code>{m[2].rsplit('.', 1)[-1] if m[1] else m[2]}</code>", html)
