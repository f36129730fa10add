"""No string switch on a registered name outside its registry's home.

Every module of the package is parsed; a comparison (``==``, ``!=``, ``in``, ``not in``,
``match``/``case``) or a ``str.startswith``/``endswith`` against the name of a registered
kind, mount or built-in setup fails the test, unless it sits in ``isp_jax/kinds/`` (the
one home of each kind). Input formats (``--format tpoint``) and grid specs (``--grid
paper``) are registries of their own that share two of those names: a comparison whose
other side names a ``format`` or a ``spec`` is theirs and is not flagged.

The same check holds for the registries of objects: a design criterion of
``design/criteria.py:CRITERIA``, a sampler of ``bayes/registry.py:SAMPLERS`` and an emcee
move of ``bayes/moves.py:MOVES`` is compared by name only in its own module (the code asks
the object instead). A criterion's name is one letter, as are TPOINT's harmonic
functions (``HDSA``...), so criteria are checked in the modules that work with designs:
those of ``isp_jax/design/`` and those that import it.
"""

import ast
import re
from pathlib import Path

import pytest

from isp_jax.bayes.moves import MOVES
from isp_jax.bayes.registry import SAMPLERS
from isp_jax.design.criteria import CRITERIA
from isp_jax.kinds import KINDS, MOUNTS, get_kind
from isp_jax.models.setups import SETUPS

ROOT = Path(__file__).parent.parent / "isp_jax"
HOME = ROOT / "kinds"
NAMES = frozenset(KINDS) | frozenset(MOUNTS) | frozenset(SETUPS)
OTHER_REGISTRIES = re.compile(r"format|spec")


def _named(node, names=NAMES) -> bool:
    """True when ``node`` is a name constant, or a tuple/list/set holding one."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, str) and node.value in names
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return any(_named(e, names) for e in node.elts)
    if isinstance(node, ast.Starred):
        return _named(node.value, names)
    return False


def switches(source: str, names=NAMES, exempt=OTHER_REGISTRIES) -> list[tuple[int, str]]:
    """``(line, text)`` of every string switch on one of ``names`` in ``source`` (a side
    matching ``exempt`` belongs to another registry)."""
    found = []

    def theirs(text: str) -> bool:
        return exempt is not None and bool(exempt.search(text))

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            others = " ".join(ast.unparse(s) for s in sides if not _named(s, names))
            if any(_named(s, names) for s in sides) and not theirs(others):
                found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            named = any(_named(a, names) for a in node.args)
            if node.func.attr in ("startswith", "endswith") and named:
                if not theirs(ast.unparse(node.func.value)):
                    found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.match_case) and _case_named(node.pattern, names):
            found.append((node.pattern.lineno, ast.unparse(node.pattern)))
    return found


def _case_named(pattern, names) -> bool:
    if isinstance(pattern, ast.MatchValue):
        return _named(pattern.value, names)
    if isinstance(pattern, ast.MatchOr):
        return any(_case_named(p, names) for p in pattern.patterns)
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


# ------------------------------------------------------------ the registries of objects


def _imports_design(path: Path) -> bool:
    """True for a module of ``isp_jax/design/`` or one that imports from it."""
    if ROOT / "design" in path.parents:
        return True
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith("isp_jax.design") or (
                node.module == "isp_jax" and any(a.name == "design" for a in node.names)
            ):
                return True
        elif isinstance(node, ast.Import) and any(
            a.name.startswith("isp_jax.design") for a in node.names
        ):
            return True
    return False


#: registry -> (its names, its home module, the modules checked)
OBJECT_REGISTRIES = {
    "criterion": (frozenset(CRITERIA), ROOT / "design" / "criteria.py", _imports_design),
    "sampler": (frozenset(SAMPLERS), ROOT / "bayes" / "registry.py", lambda p: True),
    "move": (frozenset(MOVES), ROOT / "bayes" / "moves.py", lambda p: True),
}
ALL_MODULES = sorted(ROOT.rglob("*.py"))


@pytest.mark.parametrize("registry", sorted(OBJECT_REGISTRIES))
def test_no_criterion_sampler_or_move_name_is_compared_outside_its_registry(registry):
    names, home, checked = OBJECT_REGISTRIES[registry]
    found = [
        f"{path.relative_to(ROOT.parent)} line {n}: {t}"
        for path in ALL_MODULES
        if path != home and checked(path)
        for n, t in switches(path.read_text(encoding="utf-8"), names, exempt=None)
    ]
    assert not found, (
        f"a {registry} name is compared outside {home.relative_to(ROOT.parent)}: "
        + "; ".join(found)
        + f" -- ask the {registry} object (its flags and methods) instead"
    )


def test_the_criteria_are_checked_where_designs_are_made_and_not_in_tpoint_harmonics():
    checked = {p.relative_to(ROOT).as_posix() for p in ALL_MODULES if _imports_design(p)}
    assert {"design/exchange.py", "design/plan.py", "cli/design.py"} <= checked
    assert "models/tpoint/harmonics.py" not in checked


@pytest.mark.parametrize(
    "code, names",
    [
        ('if name != "G" or info.ndim < 3: pass', CRITERIA),
        ('value = value if name == "D" else log(value)', CRITERIA),
        ('if name in ("D", "A"): pass', CRITERIA),
        ('if sampler == "emcee": pass', SAMPLERS),
        ('n = walkers if sampler != "nuts" else chains', SAMPLERS),
        ('if moves == "de": pass', MOVES),
        ('match moves:\n    case "stretch":\n        pass', MOVES),
    ],
)
def test_the_checker_sees_the_old_criterion_and_sampler_switches(code, names):
    assert switches(code, frozenset(names), exempt=None), code


@pytest.mark.parametrize(
    "code, names",
    [
        ('crit = CRITERIA["G"]', CRITERIA),
        ("if criterion.averaged_over_prior: pass", CRITERIA),
        ("if not SAMPLERS[args.sampler].checkpoints: pass", SAMPLERS),
        ("if args.moves != DEFAULT_MOVES: pass", MOVES),
    ],
)
def test_the_checker_leaves_lookups_and_flags_alone(code, names):
    assert not switches(code, frozenset(names), exempt=None), code


@pytest.mark.parametrize("registry", [CRITERIA, SAMPLERS, MOVES], ids=["criteria", "samplers",
                                                                       "moves"])  # fmt: skip
def test_every_registered_object_is_its_name_with_a_help(registry):
    for name, entry in registry.items():
        assert entry.name == name and isinstance(entry.help, str) and entry.help
