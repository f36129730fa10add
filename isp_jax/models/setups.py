"""Setups are data: a gimbal is a chain of revolute joints described in a TOML file.

The built-in setups (``paper``, ``elevation_outer``, ``altaz``) are TOML files shipped in
``isp_jax/models/setup_files/``; a user's gimbal is a file of the same format::

    name = "yaw_pitch"
    description = "a two-axis pointing gimbal"       # optional
    target = "mirror"            # or "line_of_sight"
    # mount_after = 2            # optional: joints below a platform mounting rotation
    # envelope = ["yaw", "pitch"]  # optional: the two commands a grid spec ranges over
    [[joints]]                   # from the base outward
    name = "yaw"
    axis = "z"                   # nominal lab axis at zero pose: x, y or z
    command = "yaw"              # the grid column is <command>_deg
    sign = 1                     # optional, +1 or -1
    # range_deg = [-90, 90]      # optional, default [-360, 360]
    # default = "-other_command" # optional: the command when its column is absent
    # encoder = ["scale", "eccentricity", "eccentricity2", "backlash"]  # optional terms
    [[joints]]
    name = "pitch"
    axis = "x"
    command = "pitch"

Error-term names follow from the joints (see :func:`isp_jax.models.chain.error_names`):
``<joint>_zero``, ``<joint>_tilt_<a>`` for the two lab axes other than the joint's,
``mount_x|y|z`` when ``mount_after`` is set, ``mirror_collim_x|z`` (or ``los_collim_*``),
and ``ac_zero_az``, ``ac_zero_el`` for a mirror read by an autocollimator. A joint's
``encoder`` list adds its encoder's error terms (:data:`ENCODER_TERMS`): ``<joint>_scale``
(scale-factor error), ``<joint>_ecc_cos|sin`` (eccentricity, once per revolution),
``<joint>_ecc2_cos|sin`` (twice per revolution) and ``<joint>_backlash`` (an offset of
+-half the value by the direction the joint last moved in: the grid's ``<command>_dir``
column, else the command history, :func:`isp_jax.data.directions_from_history`).

The paper's counter-rotation (platform commanded to ``(-Ω, -α)``) is the ``default`` of the
paper setup's platform joints, not a rule of the code.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from isp_jax.errors import InputError
from isp_jax.runtime.caches import bounded_cache

__all__ = ["Joint", "Setup", "SETUPS", "TARGETS", "AXES", "ENCODER_TERMS", "load_setup",
           "setup_from_dict"]  # fmt: skip

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
TARGETS = ("mirror", "line_of_sight")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_DEFAULT = re.compile(r"^\s*(-?)\s*([A-Za-z][A-Za-z0-9_]*)\s*$")
_SETUP_KEYS = {"name", "description", "target", "mount_after", "envelope", "joints"}
_JOINT_KEYS = {"name", "axis", "command", "sign", "range_deg", "default", "encoder"}
#: a joint's optional encoder errors (its ``encoder`` key) -> the error terms they add
ENCODER_TERMS = {
    "scale": ("scale",),
    "eccentricity": ("ecc_cos", "ecc_sin"),
    "eccentricity2": ("ecc2_cos", "ecc2_sin"),
    "backlash": ("backlash",),
}


@dataclasses.dataclass(frozen=True)
class Joint:
    """One revolute joint: nominal lab ``axis`` at zero pose, its ``command`` and ``sign``.

    The joint turns by ``sign * c + <name>_zero + e(c)`` about its (tilted) axis, ``c``
    its command and ``e`` its ``encoder`` errors (:data:`ENCODER_TERMS`; none by default).
    ``range_deg`` bounds the command; ``default`` is ``"name"`` or ``"-name"`` of another
    command, used when a grid gives no column for this one.
    """

    name: str
    axis: str
    command: str
    sign: int = 1
    range_deg: tuple[float, float] = (-360.0, 360.0)
    default: str | None = None
    encoder: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "encoder", tuple(self.encoder))
        unknown = [e for e in self.encoder if e not in ENCODER_TERMS]
        if unknown or len(set(self.encoder)) != len(self.encoder):
            raise ValueError(f"Joint {self.name!r}: encoder must list distinct terms of "
                             f"{', '.join(ENCODER_TERMS)}, got {list(self.encoder)}")  # fmt: skip
        if self.axis not in AXES:
            raise ValueError(f"Joint {self.name!r}: axis must be one of 'x', 'y', 'z'")
        if self.sign not in (1, -1):
            raise ValueError(f"Joint {self.name!r}: sign must be +1 or -1, got {self.sign!r}")
        object.__setattr__(self, "range_deg", tuple(float(r) for r in self.range_deg))

    @property
    def encoder_terms(self) -> tuple[str, ...]:
        """The names of the joint's encoder error terms (``<name>_scale``, ...)."""
        return tuple(f"{self.name}_{t}" for e in self.encoder for t in ENCODER_TERMS[e])

    @property
    def direction_command(self) -> str | None:
        """The key of the joint's direction of motion (``<command>_dir``, +1 or -1) when it
        has backlash, else None."""
        return f"{self.command}_dir" if "backlash" in self.encoder else None

    @property
    def tilt_axes(self) -> tuple[str, str]:
        """The two lab axes the joint axis may tilt about (all but its own)."""
        return tuple(a for a in "xyz" if a != self.axis)

    def to_dict(self) -> dict:
        out = {"name": self.name, "axis": self.axis, "command": self.command, "sign": self.sign}
        out["range_deg"] = list(self.range_deg)
        if self.default is not None:
            out["default"] = self.default
        if self.encoder:
            out["encoder"] = list(self.encoder)
        return out


@dataclasses.dataclass(frozen=True)
class Setup:
    """A measurement setup: ``joints`` from the lab outward, read at ``target``.

    ``target`` is ``"mirror"`` (a mirror normal read by an autocollimator, with readout
    zero offsets) or ``"line_of_sight"`` (a telescope's pointing). ``mount_after`` is the
    number of joints (from the lab) below the platform's mounting rotation, or ``None``.
    ``envelope`` names the two commands that grid specs and design envelopes range over
    (azimuth-like first); default the first two joints' commands.
    """

    name: str
    joints: tuple[Joint, ...]
    target: str = "mirror"
    mount_after: int | None = None
    envelope: tuple[str, ...] = ()
    # provenance only: two setups with the same geometry are equal (and share compiles)
    description: str = dataclasses.field(default="", compare=False)
    source: str = dataclasses.field(default="built-in", compare=False)

    def __post_init__(self):
        if self.target not in TARGETS:
            raise ValueError(f"Setup {self.name!r}: target must be one of {TARGETS}")
        if not self.joints:
            raise ValueError(f"Setup {self.name!r}: needs at least one joint")
        for field in ("name", "command"):
            values = [getattr(j, field) for j in self.joints]
            if len(set(values)) != len(values):
                raise ValueError(f"Setup {self.name!r}: joint {field}s must be unique: {values}")
        if self.mount_after is not None and not 0 < self.mount_after < len(self.joints):
            raise ValueError(f"Setup {self.name!r}: mount_after must lie in 1..{len(self.joints)}")
        envelope = tuple(self.envelope) or self.commands[: min(2, len(self.joints))]
        unknown = [c for c in envelope if c not in self.commands]
        if unknown or len(set(envelope)) != len(envelope):
            raise ValueError(f"Setup {self.name!r}: envelope {list(envelope)} must name commands")
        object.__setattr__(self, "envelope", envelope)
        for j in self.joints:
            if j.default is not None:
                _parse_default(j.default, self.commands, j.command)

    @property
    def commands(self) -> tuple[str, ...]:
        """The command keys of the joints, in chain order (grid columns ``<command>_deg``)."""
        return tuple(j.command for j in self.joints)

    @property
    def direction_commands(self) -> tuple[str, ...]:
        """The direction keys (``<command>_dir``) of the joints with backlash."""
        return tuple(j.direction_command for j in self.joints if j.direction_command)

    @property
    def required_commands(self) -> tuple[str, ...]:
        """The commands a grid must give (those without a ``default``)."""
        return tuple(j.command for j in self.joints if j.default is None)

    @property
    def collim_prefix(self) -> str:
        return "mirror" if self.target == "mirror" else "los"

    def joint_of(self, command: str) -> Joint:
        return next(j for j in self.joints if j.command == command)

    def complete_commands(self, given: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """All commands in chain order: ``given`` plus each absent joint's ``default``.

        A command with neither a value nor a default is an :class:`InputError`.
        """
        out = {}
        for j in self.joints:
            if j.command in given:
                out[j.command] = given[j.command]
            elif j.default is not None:
                sign, source = _parse_default(j.default, self.commands, j.command)
                if source not in given:
                    raise InputError(f"command {j.command!r} defaults to {source!r}, not given")
                out[j.command] = sign * given[source]
            else:
                raise InputError(f"setup {self.name!r}: command {j.command!r} is required")
        return out

    def pose_commands(self, first, second) -> dict:
        """All commands at envelope values ``(first, second)`` (e.g. the turntable's (Ω, α)).

        The two ``envelope`` commands take the given values (broadcast together), the
        others their ``default``, or 0 when they have none. Works on numpy and traced arrays.
        """
        import jax
        import jax.numpy as jnp

        traced = any(isinstance(x, jax.core.Tracer) for x in (first, second))
        xp = jnp if traced else np  # numpy stays numpy: no eager JAX operations to compile
        first, second = xp.broadcast_arrays(xp.asarray(first), xp.asarray(second))
        given = dict(zip(self.envelope, (first, second), strict=False))
        for j in self.joints:
            if j.command not in given and j.default is None:
                given[j.command] = xp.zeros_like(first)
        return self.complete_commands(given)

    def is_default(self, command: str, commands: Mapping[str, np.ndarray]) -> bool:
        """True when ``commands[command]`` equals its joint's default (so a writer may omit it)."""
        j = self.joint_of(command)
        if j.default is None:
            return False
        sign, source = _parse_default(j.default, self.commands, j.command)
        return bool(np.array_equal(commands[command], sign * np.asarray(commands[source])))

    def to_dict(self) -> dict:
        """The TOML/JSON structure of this setup (``setup_from_dict`` reads it back)."""
        out = {"name": self.name, "description": self.description, "target": self.target}
        if self.mount_after is not None:
            out["mount_after"] = self.mount_after
        out["envelope"] = list(self.envelope)
        out["joints"] = [j.to_dict() for j in self.joints]
        return out


def _parse_default(text: str, commands, own: str) -> tuple[float, str]:
    m = _DEFAULT.match(str(text))
    if not m or m.group(2) not in commands or m.group(2) == own:
        raise ValueError(
            f"default {text!r} of {own!r} must be 'name' or '-name' of another command"
        )
    return (-1.0 if m.group(1) else 1.0), m.group(2)


# ---------------------------------------------------------------- reading TOML


def _fail(where, key: str, reason: str):
    raise InputError(f"key {key!r}: {reason}", path=where)


def _string(obj, key, where, *, required=True, pattern=None, choices=None):
    if key not in obj:
        if required:
            _fail(where, key, "is required")
        return None
    value = obj[key]
    if not isinstance(value, str) or not value.strip():
        _fail(where, key, f"must be a non-empty string, got {value!r}")
    if pattern is not None and not pattern.match(value):
        _fail(where, key, f"{value!r} must be letters, digits and _ (starting with a letter)")
    if choices is not None and value not in choices:
        _fail(where, key, f"{value!r} must be one of {', '.join(choices)}")
    return value


def _joint(obj, k: int, where) -> Joint:
    key = f"joints[{k}]"
    if not isinstance(obj, dict):
        _fail(where, key, "must be a table ([[joints]])")
    unknown = sorted(set(obj) - _JOINT_KEYS)
    if unknown:
        _fail(where, f"{key}.{unknown[0]}", f"unknown key; valid: {', '.join(sorted(_JOINT_KEYS))}")
    name = _string(obj, "name", where, pattern=_NAME) if "name" in obj else None
    if name is None:
        _fail(where, f"{key}.name", "is required")
    axis = _string(obj, "axis", where, choices=tuple(AXES)) if "axis" in obj else None
    if axis is None:
        _fail(where, f"{key}.axis", "is required (x, y or z)")
    command = _string(obj, "command", where, required=False, pattern=_NAME) or name
    sign = obj.get("sign", 1)
    if isinstance(sign, bool) or sign not in (1, -1):
        _fail(where, f"{key}.sign", f"must be 1 or -1, got {sign!r}")
    rng = obj.get("range_deg", [-360.0, 360.0])
    ok = isinstance(rng, list) and len(rng) == 2 and all(_is_number(r) for r in rng)
    if not ok or not (-360.0 <= rng[0] < rng[1] <= 360.0):
        _fail(where, f"{key}.range_deg", f"must be [low, high] degrees within +-360, got {rng!r}")
    default = obj.get("default")
    if default is not None and not isinstance(default, str):
        _fail(where, f"{key}.default", f"must be 'name' or '-name' of a command, got {default!r}")
    encoder = obj.get("encoder", [])
    if (not isinstance(encoder, list) or any(e not in ENCODER_TERMS for e in encoder)
            or len(set(encoder)) != len(encoder)):  # fmt: skip
        terms = ", ".join(ENCODER_TERMS)
        _fail(where, f"{key}.encoder", f"must list distinct terms of {terms}, got {encoder!r}")
    return Joint(name, axis, command, int(sign), tuple(rng), default, tuple(encoder))


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def setup_from_dict(obj: Mapping, *, source: str = "<dict>") -> Setup:
    """A :class:`Setup` from its TOML/JSON structure; InputError naming the key and reason."""
    if not isinstance(obj, Mapping):
        raise InputError("a setup must be a table of keys", path=source)
    unknown = sorted(set(obj) - _SETUP_KEYS)
    if unknown:
        _fail(source, unknown[0], f"unknown key; valid: {', '.join(sorted(_SETUP_KEYS))}")
    name = _string(obj, "name", source, pattern=_NAME)
    target = _string(obj, "target", source, required=False, choices=TARGETS) or "mirror"
    description = obj.get("description", "")
    if not isinstance(description, str):
        _fail(source, "description", "must be a string")
    joints = obj.get("joints")
    if not isinstance(joints, list) or not joints:
        _fail(source, "joints", "needs at least one [[joints]] table")
    joints = tuple(_joint(j, k, source) for k, j in enumerate(joints))
    mount = obj.get("mount_after")
    if mount is not None and (isinstance(mount, bool) or not isinstance(mount, int)):
        _fail(source, "mount_after", f"must be an integer, got {mount!r}")
    envelope = obj.get("envelope", [])
    if not isinstance(envelope, list) or not all(isinstance(e, str) for e in envelope):
        _fail(source, "envelope", "must be a list of command names")
    try:
        return Setup(name, joints, target, mount, tuple(envelope), description, source)
    except ValueError as exc:
        raise InputError(str(exc), path=source) from None


def _read_toml(path: Path) -> dict:
    import tomllib  # lazy: a setup file read on first use (a pointing fit reads none)

    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such setup file", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the setup file: {exc}", path=path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path=path) from None


def _builtin_dir() -> Path:
    return Path(__file__).parent / "setup_files"


@bounded_cache(1)
def _builtins() -> dict[str, Setup]:
    found = {}
    for path in sorted(_builtin_dir().glob("*.toml")):
        setup = setup_from_dict(_read_toml(path), source="built-in")
        found[setup.name] = setup
    return found


class _Registry(Mapping):
    """The built-in setups by name, read from their TOML files on first use."""

    def __getitem__(self, name):
        return _builtins()[name]

    def __iter__(self):
        return iter(_builtins())

    def __len__(self):
        return len(_builtins())

    def __repr__(self):
        return f"SETUPS({', '.join(self)})"


#: the built-in setups, name -> :class:`Setup` (from ``isp_jax/models/setup_files/*.toml``)
SETUPS: Mapping[str, Setup] = _Registry()


def load_setup(setup: Setup | str | os.PathLike) -> Setup:
    """A :class:`Setup` from a built-in name, a ``.toml`` path, or a ``Setup`` (returned as is).

    Raises:
        InputError: an unknown name (the message lists the built-in ones) or a malformed file
            (file, key and reason).
    """
    if isinstance(setup, Setup):
        return setup
    if isinstance(setup, Mapping):
        return setup_from_dict(setup)
    if not isinstance(setup, str | os.PathLike):
        raise InputError(f"setup must be a name, a TOML file or a Setup, got {setup!r}")
    text = os.fspath(setup)
    if text in SETUPS:
        return SETUPS[text]
    if text.endswith(".toml") or os.sep in text or Path(text).is_file():
        path = Path(text)
        return setup_from_dict(_read_toml(path), source=str(path))
    raise InputError(f"unknown setup {text!r}; expected one of {', '.join(SETUPS)} or a .toml file")
