"""The exact kinematic forward model: a chain of revolute joints read as (azimuth, elevation).

Setups (the chains) are data: :mod:`isp_jax.models.setups` reads them from TOML files.

Frames and conventions (ARCHITECTURE.md): lab frame with y horizontal from the
mirror toward the autocollimator (North for a telescope), z up, x completing a
right-handed frame (East). Every joint rotation is active and right-handed; the
mirror normal (or line of sight) is nominally +y. Readouts of the unit vector n::

    azimuth   A = atan2(n_x, n_y) (+ ac_zero_az)     in (-pi, pi]
    elevation E = asin(n_z)       (+ ac_zero_el)     (evaluated as atan2(n_z, |n_xy|))

Construction, from the lab outward (every rotation a unit quaternion)::

    q_lab_target = J_1 J_2 ... [M] ... J_n,        n = q_lab_target C y
    J_k = T_k R(a_k, s_k c_k + z_k) T_k*,          T_k = exp(t_ka e_a + t_kb e_b)
    M   = exp(m_x x + m_y y + m_z z),              C = exp(c_x x + c_z z)

``R(a, angle)`` is the rotation about the nominal axis ``a``, ``s_k`` the joint's
sign, ``c_k`` its commanded angle and ``z_k`` its zero offset (``J_zero``). The
axis tilt ``T_k`` turns the joint axis about the two other axes of the previous
body (the lab axes at zero pose); the conjugation makes it a pure axis tilt
(no effect at a zero joint angle), so it is not the same as a mounting rotation.
``M`` (``mount_*``) sits between the turntable and the platform, ``C``
(``mirror_collim_*`` or ``los_collim_*``) is the fixed small rotation of the
normal in the last body.

First-order effects (derived once, used for every term): a small lab-frame
rotation vector ``w`` moves n by ``w x n``, so, at the ideal readout (A, E)::

    δA = -w_z + tan E (w_x sin A + w_y cos A),      δE = w_x cos A - w_y sin A     (G)

A small rotation ``p e`` inserted after the partial chain ``P`` (in that body's
frame) is the lab rotation ``w = p P e``. Hence, with ``P_k`` the nominal chain
inside joint k and ``R_k`` joint k's own nominal rotation: ``J_zero`` ->
``w = p P_k a_k``; ``J_tilt_b`` -> ``w = p P_k (e_b - R_k e_b)``; ``mount_m`` ->
``w = p P_mount e_m``; ``*_collim_m`` -> ``w = p Q e_m`` (Q the whole chain);
``ac_zero_az`` -> ``δA = p``, ``ac_zero_el`` -> ``δE = p``. :func:`error_terms`
writes each out for a given setup.

Degeneracies a fit must know about: ``mount_z`` and ``platform_az_zero`` have the
same first-order effect at every pose (identical when the platform azimuth axis
is not tilted), and so do the zero offset of a first joint about z
(``turntable_az_zero``) and ``-ac_zero_az`` (identical when that axis is not
tilted). The counter-rotated poses add more; see
``isp_jax.information.identifiability``.

Ideal ``paper`` chain at (Ω, α, -Ω, -α) (tests/test_chain.py):
``A = -η - Ω³ α² / 8 + ...`` (η of eq. 34, itself ``Ω α² / 2 + ...``) and
``E = asin(sin α cos α (cos Ω - 1)) ≈ -α Ω² / 2``, an elevation coupling of the same
order as η. With the turntable elevation axis outermost both are exactly zero.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from isp_jax._float64 import float64
from isp_jax.algebra.quaternion import (
    from_axis_angle_parts,
    from_axis_cos_sin_parts,
    from_rotvec_parts,
    qmul_parts,
    qrotate_parts,
    rotate_axis_parts,
)
from isp_jax.errors import InputError
from isp_jax.models.setups import AXES, SETUPS, Joint, Setup, load_setup  # noqa: F401 (AXES re-exported)
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.runtime.fusion import ZERO, materialised

__all__ = [
    "Joint",
    "Setup",
    "SETUPS",
    "load_setup",
    "error_names",
    "error_terms",
    "readout",
    "simulate_readout",
    "counter_rotated_commands",
]


def _as_setup(setup) -> Setup:
    return load_setup(setup)


def error_names(setup: Setup | str) -> tuple[str, ...]:
    """All error-term names of ``setup``: joints (zero, tilts), mount, collimation, readout."""
    setup = _as_setup(setup)
    names = []
    for j in setup.joints:
        names += [f"{j.name}_zero"] + [f"{j.name}_tilt_{a}" for a in j.tilt_axes]
        names += j.encoder_terms
    if setup.mount_after is not None:
        names += ["mount_x", "mount_y", "mount_z"]
    names += [f"{setup.collim_prefix}_collim_x", f"{setup.collim_prefix}_collim_z"]
    if setup.target == "mirror":
        names += ["ac_zero_az", "ac_zero_el"]
    return tuple(names)


# ---------------------------------------------------------------- the forward model


# Quaternions and vectors here are component tuples (isp_jax.algebra.quaternion's *_parts
# kernels), with the runtime's exact zero ZERO where a component is known to be zero: the
# nominal axes are lab axes, so most components of an untilted joint are never traced.
# tests/test_chain.py checks the chain against an independent scipy composition.

_INDEX = {"x": 0, "y": 1, "z": 2}


def _lab_axis(k: int) -> tuple:
    return tuple(1.0 if i == k else ZERO for i in range(3))


def _small_rotvec(errors: Mapping[str, Array], prefix: str, axes: str) -> tuple | None:
    """The rotation vector ``sum_a errors[prefix_a] e_a`` as components, or None if none."""
    parts = [errors.get(f"{prefix}_{a}", ZERO) if a in axes else ZERO for a in "xyz"]
    return None if all(p is ZERO for p in parts) else tuple(parts)


def _error_factors(setup: Setup, errors: Mapping[str, Array]) -> dict:
    """What depends on the error terms only, computed once per parameter set: each joint's
    tilted axis ``T a`` and the cosine and sine of half its offset, the mount rotation and
    the boresight ``C y`` (:func:`isp_jax.runtime.fusion.materialised`: XLA otherwise
    evaluates them again for every pose)."""
    joints = []
    for joint in setup.joints:
        axis = _lab_axis(_INDEX[joint.axis])
        tilt = _small_rotvec(errors, f"{joint.name}_tilt", "".join(joint.tilt_axes))
        # T R(a, angle) T* == R(T a, angle): rotate the axis, not the whole rotation.
        axis = axis if tilt is None else rotate_axis_parts(axis, tilt)
        zero = errors.get(f"{joint.name}_zero")
        joints.append((axis, None if zero is None else (jnp.cos(0.5 * zero), jnp.sin(0.5 * zero))))
    mount = _small_rotvec(errors, "mount", "xyz") if setup.mount_after is not None else None
    collim = _small_rotvec(errors, f"{setup.collim_prefix}_collim", "xz")
    boresight = _lab_axis(1)
    return materialised({
        "joints": joints,
        "mount": None if mount is None else from_rotvec_parts(mount),
        "boresight": boresight if collim is None else rotate_axis_parts(boresight, collim),
    })  # fmt: skip


def _joint_rotation(joint: Joint, factors: tuple, command: Array) -> tuple:
    """``T R(a, s c + z) T*``: the joint's rotation about its tilted axis ``T a``, from its
    factors (:func:`_error_factors`). cos and sin of ``(s c + z)/2`` by the sum formulas:
    the offset's pair is computed once per parameter set, the command's once per pose."""
    axis, offset = factors
    if offset is None:
        return from_axis_angle_parts(axis, joint.sign * command)
    c = 0.5 * joint.sign * command
    (cos_z, sin_z), cos_c, sin_c = offset, jnp.cos(c), jnp.sin(c)
    cos_half, sin_half = cos_c * cos_z - sin_c * sin_z, sin_c * cos_z + cos_c * sin_z
    return from_axis_cos_sin_parts(axis, cos_half, sin_half)


def _encoder_error(joint: Joint, errors: Mapping[str, Array], commands) -> Array | None:
    """``e(c)``, the joint's encoder error at its command ``c`` (rad), or None if it has none:
    scale ``p c``, eccentricity ``p_cos cos c + p_sin sin c`` (and of ``2c``), backlash
    ``p d / 2`` with ``d`` the direction of the last motion (+1, -1; 0, the middle of the
    dead band, where no direction is given)."""
    c = commands[joint.command]
    parts = []
    for suffix, fn in _ENCODER_FUNCTIONS.items():
        value = errors.get(f"{joint.name}_{suffix}")
        if value is not None:
            parts.append(value * fn(c))
    value = errors.get(f"{joint.name}_backlash")
    direction = commands.get(joint.direction_command) if joint.direction_command else None
    if value is not None and direction is not None:
        parts.append(0.5 * value * direction)
    return sum(parts[1:], parts[0]) if parts else None


_ENCODER_FUNCTIONS = {
    "scale": lambda c: c,
    "ecc_cos": jnp.cos,
    "ecc_sin": jnp.sin,
    "ecc2_cos": lambda c: jnp.cos(2.0 * c),
    "ecc2_sin": lambda c: jnp.sin(2.0 * c),
}


def _chain(setup: Setup, factors: dict, commands: Mapping[str, Array], errors=None) -> tuple:
    """``q_lab_target``: the product of the joints (and the mount) from the lab outward
    (``errors``: the encoder errors' values, :func:`_encoder_error`)."""
    q = None
    for k, joint in enumerate(setup.joints):
        if k == setup.mount_after and factors["mount"] is not None:
            q = qmul_parts(q, factors["mount"])
        command = commands[joint.command]
        encoder = _encoder_error(joint, errors or {}, commands) if joint.encoder else None
        if encoder is not None:  # s c + z + e(c) = s (c + s e(c)) + z
            command = command + joint.sign * encoder
        r = _joint_rotation(joint, factors["joints"][k], command)
        q = r if q is None else qmul_parts(q, r)
    return q


def _az_el(n: tuple) -> tuple[Array, Array]:
    """Azimuth ``atan2(n_x, n_y)`` and elevation ``asin(n_z)`` of unit vectors ``n``.

    The elevation is evaluated as ``atan2(n_z, |n_xy|)`` (accurate near ±90°,
    no asin clipping); ``|n_xy|`` uses a safe square root so gradients stay
    finite. At the zenith the azimuth itself is undefined.
    """
    nx, ny, nz = n
    sq = nx**2 + ny**2
    small = sq < jnp.finfo(sq.dtype).tiny
    horizontal = jnp.where(small, 0.0, jnp.sqrt(jnp.where(small, 1.0, sq)))
    return jnp.arctan2(nx, ny), jnp.arctan2(nz, horizontal)


def _checked(
    setup: Setup, errors: Mapping[str, ArrayLike] | None, commands: Mapping[str, ArrayLike]
) -> tuple[dict[str, Array], dict[str, Array]]:
    errors = dict(errors or {})
    valid = error_names(setup)
    unknown = sorted(set(errors) - set(valid))
    if unknown:
        raise InputError(
            f"errors: unknown names {unknown} for setup {setup.name!r}; valid: {valid}"
        )
    missing = [c for c in setup.commands if c not in commands]
    extra = sorted(set(commands) - set(setup.commands) - set(setup.direction_commands))
    if missing or extra:
        raise InputError(
            f"commands: setup {setup.name!r} needs exactly {setup.commands}; "
            f"missing {missing}, unknown {extra}"
        )
    keys = (*setup.commands, *(d for d in setup.direction_commands if d in commands))
    return (
        {k: _as_float(v) for k, v in errors.items()},
        {k: _as_float(commands[k]) for k in keys},
    )


def _as_float(x: ArrayLike) -> Array:
    """A JAX array of a floating dtype (integers such as ``0`` become the default float)."""
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.inexact) else x.astype(jnp.result_type(float))


def readout(
    setup: Setup | str,
    errors: Mapping[str, ArrayLike] | None,
    commands: Mapping[str, ArrayLike],
) -> tuple[Array, Array]:
    """Exact readout ``(A, E)`` in radians of ``setup`` at ``commands`` with ``errors``.

    ``errors``: name -> radians (see :func:`error_names`; missing names are zero,
    unknown names raise). ``commands``: command key -> radians, broadcast with each
    other and with the errors; a joint with backlash may also have its direction of
    motion ``<command>_dir`` (+1 or -1; without it the middle of the dead band). Pure and
    jittable with ``setup`` static, vmappable over poses and parameter sets,
    differentiable in the errors. Azimuth in ``(-pi, pi]`` before ``ac_zero_az`` is
    added: wrap residuals with :func:`wrap_angle`.
    """
    setup = _as_setup(setup)
    errors, commands = _checked(setup, errors, commands)
    return _readout(setup, errors, commands)


@small_program_jit(static_argnums=0)
def _readout(setup: Setup, errors: dict[str, Array], commands: dict[str, Array]):
    # Jitted so that eager calls compile once per (setup, error names, shapes)
    # instead of dispatching each small op; inside a caller's jit it is inlined.
    factors = _error_factors(setup, errors)
    q = _chain(setup, factors, commands, errors)
    n = qrotate_parts(q, factors["boresight"])
    shape = jnp.broadcast_shapes(*(jnp.shape(c) for c in (*q, *n) if c is not ZERO))
    n = tuple(jnp.zeros(shape) if c is ZERO else jnp.broadcast_to(c, shape) for c in n)
    az, el = _az_el(n)
    az, el = az + errors.get("ac_zero_az", 0.0), el + errors.get("ac_zero_el", 0.0)
    # Materialise both readouts: a caller that concatenates them (the residuals) otherwise
    # lets XLA's CPU fusion evaluate the chain inside the concatenation, which under
    # vmap + jvp (the batched Jacobian) ran many times slower than either channel alone.
    return tuple(jax.lax.optimization_barrier((az, el)))


@float64
def simulate_readout(
    setup: Setup | str,
    errors: Mapping[str, ArrayLike] | None,
    commands: Mapping[str, ArrayLike],
) -> tuple[Array, Array]:
    """:func:`readout` for direct use: float64 inputs and outputs whatever the global flag."""
    errors = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in (errors or {}).items()}
    commands = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in commands.items()}
    return readout(setup, errors, commands)


def counter_rotated_commands(omega: ArrayLike, alpha: ArrayLike) -> dict[str, Array]:
    """Commands of the paper's calibration: turntable ``(Ω, α)``, platform ``(-Ω, -α)`` (rad).

    The platform's defaults of the ``paper`` setup file; see :meth:`Setup.pose_commands`.
    """
    return SETUPS["paper"].pose_commands(omega, alpha)


# ------------------------------------------------- documentation of every error term

_G_RULE = (
    "(δA, δE) = G(A, E) w: δA = -w_z + tan E (w_x sin A + w_y cos A), δE = w_x cos A - w_y sin A"
)


def _rot_text(joint: Joint) -> str:
    arg = joint.command if joint.sign == 1 else f"-{joint.command}"
    return f"R{joint.axis}({arg})"


def _prefix_text(setup: Setup, k: int) -> str:
    return " ".join(_rot_text(j) for j in setup.joints[:k]) or "I"


def _joint_terms(setup: Setup, k: int) -> dict[str, tuple[str, str]]:
    j, p = setup.joints[k], _prefix_text(setup, k)
    terms = {
        f"{j.name}_zero": (
            f"encoder zero offset of {j.name}, added to its angle (rad)",
            f"w = p {p} {j.axis}^; {_G_RULE}",
        )
    }
    axis_rule = f"w = e(c) {p} {j.axis}^, c = {j.command}; {_G_RULE}"
    encoder = {
        "scale": ("encoder scale-factor error of {j}: e = p c (rad per rad of command)",
                  "e = p c"),
        "ecc_cos": ("encoder eccentricity of {j}, once per revolution: e = p cos c (rad)",
                    "e = p cos c"),
        "ecc_sin": ("encoder eccentricity of {j}, once per revolution: e = p sin c (rad)",
                    "e = p sin c"),
        "ecc2_cos": ("encoder error of {j} twice per revolution: e = p cos 2c (rad)",
                     "e = p cos 2c"),
        "ecc2_sin": ("encoder error of {j} twice per revolution: e = p sin 2c (rad)",
                     "e = p sin 2c"),
        "backlash": ("backlash of {j}: e = +-p/2 by the direction of its last motion (rad)",
                     "e = p d / 2, d = " + (j.direction_command or "") + " (+1, -1)"),
    }  # fmt: skip
    for name in j.encoder_terms:
        meaning, effect = encoder[name.removeprefix(f"{j.name}_")]
        terms[name] = (meaning.format(j=j.name), f"{effect}; {axis_rule}")
    for a in j.tilt_axes:
        terms[f"{j.name}_tilt_{a}"] = (
            f"tilt of the {j.name} axis about the previous body's {a} axis (rad)",
            f"w = p {p} ({a}^ - {_rot_text(j)} {a}^); {_G_RULE}",
        )
    return terms


def _fixed_terms(setup: Setup) -> dict[str, tuple[str, str]]:
    terms = {}
    if setup.mount_after is not None:
        p = _prefix_text(setup, setup.mount_after)
        for a in "xyz":
            terms[f"mount_{a}"] = (
                f"mounting rotation of the platform on the turntable about {a} (rad)",
                f"w = p {p} {a}^; {_G_RULE}",
            )
    q, what = _prefix_text(setup, len(setup.joints)), setup.collim_prefix
    for a in "xz":
        terms[f"{what}_collim_{a}"] = (
            f"collimation: fixed rotation of the {what} normal about the last body's {a} (rad)",
            f"w = p {q} {a}^; {_G_RULE}",
        )
    if setup.target == "mirror":
        terms["ac_zero_az"] = ("autocollimator azimuth zero offset (rad)", "δA = p, δE = 0")
        terms["ac_zero_el"] = ("autocollimator elevation zero offset (rad)", "δA = 0, δE = p")
    return terms


def error_terms(setup: Setup | str) -> dict[str, tuple[str, str]]:
    """Per error name of ``setup``: (one-line meaning, first-order effect on (δA, δE)).

    ``p`` is the term's value, ``x^ y^ z^`` the lab unit vectors, ``Ra(c)`` the
    nominal joint rotations, (A, E) the ideal readout; see the module docstring.
    """
    setup = _as_setup(setup)
    terms = {}
    for k in range(len(setup.joints)):
        terms |= _joint_terms(setup, k)
    terms |= _fixed_terms(setup)
    return terms
