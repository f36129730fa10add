"""The package's layers, as ARCHITECTURE.md states them: imports go one way, no cycles.

Every ``import`` in every module (module level and inside functions) is parsed. A module
may import modules of its own layer or of layers to its left. The package root
(``isp_jax/__init__.py``) re-exports the public names up to the workflow (``calibrate``),
so a bare ``import isp_jax`` (or ``from isp_jax import name``) counts as an import of the
workflow layer: no lower layer may do it. A cycle among modules fails.
Each package (a folder with ``__init__.py``) lies in one layer: all its modules share it.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent / "isp_jax"

#: left to right, one entry per package or top-level module: a module's layer is that of
#: the longest prefix listed, and every package lies in one layer
LAYERS = (
    ("base", ("isp_jax._float64", "isp_jax.errors", "isp_jax.units", "isp_jax.outputs",
              "isp_jax._textfile", "isp_jax._lazy", "isp_jax.runtime",
              "isp_jax._progress", "isp_jax._arguments", "isp_jax._version")),
    ("algebra", ("isp_jax.algebra",)),
    ("models", ("isp_jax.rotation", "isp_jax.models")),
    ("io", ("isp_jax.data", "isp_jax.io")),
    # the information content of a problem (Jacobian, rank, covariance: pure linear algebra)
    # sits with the problem, since build_problem chooses default free sets with it;
    # the model kinds build problems, and the catalog of terms asks the kinds for theirs
    ("problem", ("isp_jax.problem", "isp_jax.build", "isp_jax.simulate", "isp_jax.pointing",
                 "isp_jax.kinds", "isp_jax.information")),
    ("inference", ("isp_jax.fitting", "isp_jax.bayes", "isp_jax.stats", "isp_jax.sweep",
                   "isp_jax.selection")),
    ("use", ("isp_jax.apply", "isp_jax.design", "isp_jax.export")),
    ("reports", ("isp_jax.report",)),
    ("workflow", ("isp_jax.session", "isp_jax.workflows")),
    ("cli", ("isp_jax.cli", "isp_jax.__main__")),
)  # fmt: skip


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


#: the layer of the package root itself: it re-exports ``calibrate`` (isp_jax.workflows)
ROOT_LAYER = "workflow"


def _layer(module: str, layers=None) -> int | None:
    if module == "isp_jax":
        return [name for name, _ in layers or LAYERS].index(ROOT_LAYER)
    best, found = -1, None
    for index, (_, prefixes) in enumerate(layers or LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, found = len(prefix), index
    return found


def _imports(path: Path, module: str, modules) -> set[str]:
    """The isp_jax modules ``module`` imports (``from pkg import sub`` counts as ``pkg.sub``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            subs = {f"{base}.{a.name}" for a in node.names} & set(modules)
            names_only = len(subs) < len(node.names)
            found |= subs | ({base} if names_only else set())
    return {m for m in found if m == "isp_jax" or m.startswith("isp_jax.")}


def _modules() -> dict[str, set[str]]:
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        if name == "isp_jax":
            continue
        graph[name] = {m for m in _imports(path, name, paths) if m in paths and m != name}
    return graph


GRAPH = _modules()


def test_every_module_has_a_layer():
    missing = sorted(m for m in GRAPH if _layer(m) is None)
    assert not missing, f"add these modules to LAYERS and ARCHITECTURE.md: {missing}"


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_go_one_way(module):
    own = _layer(module)
    against = sorted(m for m in GRAPH[module] if (_layer(m) or 0) > own)
    names = {i: n for i, (n, _) in enumerate(LAYERS)}
    assert not against, (
        f"{module} ({names[own]}) imports {[(m, names[_layer(m)]) for m in against]}"
    )


def _cycle() -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(GRAPH):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_cycle():
    assert _cycle() is None, f"import cycle: {' -> '.join(_cycle())}"


def test_the_checker_sees_a_cycle_and_a_wrong_direction():
    """The rules above can fail: a planted cycle and an upward import are caught."""
    saved = dict(GRAPH)
    try:
        GRAPH["isp_jax.units"] = {"isp_jax.errors"}
        GRAPH["isp_jax.errors"] = {"isp_jax.units"}
        assert _cycle() is not None
    finally:
        GRAPH.clear()
        GRAPH.update(saved)
    assert _layer("isp_jax.cli.fit") > _layer("isp_jax.fitting.single") > _layer("isp_jax.data")


def test_a_bare_package_import_counts_as_the_workflow_layer(tmp_path):
    """``import isp_jax`` or ``from isp_jax import name`` in a lower layer is an upward
    import (the root loads the workflow's names), whether at module level or in a function."""
    planted = tmp_path / "planted.py"
    for text in ("import isp_jax\n", "def f():\n    from isp_jax import __version__\n"):
        planted.write_text(text, encoding="utf-8")
        found = _imports(planted, "isp_jax.outputs", {"isp_jax": None})
        assert found == {"isp_jax"}
        assert _layer("isp_jax") > _layer("isp_jax.outputs")
    assert _layer("isp_jax") == _layer("isp_jax.workflows.fit") < _layer("isp_jax.cli")


def _packages() -> list[str]:
    """Every package under isp_jax (a folder with ``__init__.py``), the root excepted."""
    return sorted(_module_name(p) for p in ROOT.rglob("__init__.py") if p.parent != ROOT)


def _split_packages(layers=None) -> dict[str, list[str]]:
    """Each package whose modules (its subpackages' too) do not all share its layer."""
    split = {}
    for package in _packages():
        own = _layer(package, layers)
        inside = [m for m in GRAPH if m.startswith(package + ".")]
        if others := sorted(m for m in inside if _layer(m, layers) != own):
            split[package] = others
    return split


def test_every_package_lies_in_one_layer():
    assert not _split_packages(), f"packages spanning layers: {_split_packages()}"


def test_the_package_check_sees_a_module_in_another_layer():
    """A per-module exception inside a package is caught."""
    planted = (*LAYERS[:-1], ("cli", (*LAYERS[-1][1], "isp_jax.fitting.single")))
    assert _split_packages(planted) == {"isp_jax.fitting": ["isp_jax.fitting.single"]}
    assert {"isp_jax.io", "isp_jax.information", "isp_jax.selection",
            "isp_jax.models.tpoint", "isp_jax.pointing"} <= set(_packages())  # fmt: skip


def test_architecture_md_names_every_package_and_layer():
    text = (ROOT.parent / "ARCHITECTURE.md").read_text(encoding="utf-8")
    for name, prefixes in LAYERS:
        assert name in text
        for prefix in prefixes:
            if (ROOT.parent / Path(*prefix.split("."))).exists() or prefix in GRAPH:
                assert prefix.replace("isp_jax.", "isp_jax/").replace(".", "/") in text, prefix


def test_no_test_module_imports_another():
    """Shared test code lives in tests/helpers.py and conftest.py, not in test modules."""
    tests = Path(__file__).parent
    offenders = []
    for path in sorted(tests.glob("test_*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            offenders += [
                f"{path.name}: {n}" for n in names if n.split(".")[-1].startswith("test_")
            ]
    assert not offenders, offenders


def test_the_kinds_do_not_import_the_pointing_problems():
    """The mounts' chains are the kinematic kind's data (``kinds/mounts/``) and a run's
    residual layout is ``kinds/run.py``: ``pointing/`` builds on the kinds, not the reverse."""
    inside = {m: deps for m, deps in GRAPH.items() if m.startswith("isp_jax.kinds")}
    upward = sorted((m, d) for m, deps in inside.items() for d in deps
                    if d.startswith("isp_jax.pointing"))  # fmt: skip
    assert not upward, upward
    assert {"isp_jax.kinds.mounts.altaz", "isp_jax.kinds.mounts.equat", "isp_jax.kinds.run"} <= set(
        GRAPH
    )
