"""No string switch on a model kind or a mount outside ``isp_jax/kinds/``.

Every module of the package is parsed; a comparison (``==``, ``!=``, ``in``, ``not in``,
``match``/``case``) or a ``str.startswith``/``endswith`` against the name of a registered
kind, mount or built-in setup fails the test, unless it sits in ``isp_jax/kinds/`` (the
one home of each kind). Input formats (``--format tpoint``) and grid specs (``--grid
paper``) are registries of their own that share two of those names: a comparison whose
other side names a ``format`` or a ``spec`` is theirs and is not flagged.
"""

import ast
import re
from pathlib import Path

import pytest

from isp_jax.kinds import KINDS, MOUNTS, get_kind
from isp_jax.models.setups import SETUPS

ROOT = Path(__file__).parent.parent / "isp_jax"
HOME = ROOT / "kinds"
NAMES = frozenset(KINDS) | frozenset(MOUNTS) | frozenset(SETUPS)
OTHER_REGISTRIES = re.compile(r"format|spec")


def _named(node) -> bool:
    """True when ``node`` is a name constant, or a tuple/list/set holding one."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and node.value in NAMES
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return any(_named(e) for e in node.elts)
    if isinstance(node, ast.Starred):
        return _named(node.value)
    return False


def switches(source: str) -> list[tuple[int, str]]:
    """``(line, text)`` of every string switch on a kind or mount name in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            others = " ".join(ast.unparse(s) for s in sides if not _named(s))
            if any(_named(s) for s in sides) and not OTHER_REGISTRIES.search(others):
                found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in ("startswith", "endswith") and any(map(_named, node.args)):
                if not OTHER_REGISTRIES.search(ast.unparse(node.func.value)):
                    found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.match_case) and _case_named(node.pattern):
            found.append((node.pattern.lineno, ast.unparse(node.pattern)))
    return found


def _case_named(pattern) -> bool:
    if isinstance(pattern, ast.MatchValue):
        return _named(pattern.value)
    if isinstance(pattern, ast.MatchOr):
        return any(_case_named(p) for p in pattern.patterns)
    return False


MODULES = sorted(p for p in ROOT.rglob("*.py") if HOME not in p.parents)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT.parent)))
def test_no_kind_or_mount_name_is_compared_outside_the_registry(path):
    found = switches(path.read_text(encoding="utf-8"))
    assert not found, (
        f"{path.relative_to(ROOT.parent)} compares a model kind or mount name: "
        + "; ".join(f"line {n}: {t}" for n, t in found)
        + " -- ask the kind (isp_jax.kinds.get_kind) or the mount (isp_jax.kinds.mount_of)"
    )


@pytest.mark.parametrize(
    "code",
    [
        'if model == "tpoint": pass',
        'x = kind != "paper"',
        'if setup in ("paper", "altaz"): pass',
        'if mount == "equat": pass',
        'ok = run.mount.startswith("equat")',
        'if "kinematic" not in names: pass',
        'y = a if m == "altaz" else b',
        'match model:\n    case "tpoint":\n        pass',
        'if problem.info.setup == "elevation_outer": pass',
    ],
)
def test_the_checker_sees_each_kind_of_switch(code):
    assert switches(code), code


@pytest.mark.parametrize(
    "code",
    [
        'if format == "tpoint": pass',  # the input format of that name
        'if spec.strip().lower() == "paper": pass',  # the paper's grid spec
        "kind = get_kind(model)",
        'x = {"altaz": 1, "equat": 2}[mount]',
        'if model in kinds_for("grid"): pass',
    ],
)
def test_the_checker_leaves_other_registries_and_lookups_alone(code):
    assert not switches(code), code


def test_the_kinds_home_is_where_the_names_are_compared():
    """The check is not vacuous: the kinds' own modules do compare names."""
    assert any(switches(p.read_text(encoding="utf-8")) for p in HOME.glob("*.py"))


def test_every_registered_name_is_its_kind():
    for name, kind in KINDS.items():
        assert kind.name == name and get_kind(name) is kind
