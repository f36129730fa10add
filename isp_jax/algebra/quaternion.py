"""Quaternions, stored scalar first ``(w, x, y, z)`` (paper eqs 1-17).

Pure kernels on arrays of shape ``(..., 4)`` (any leading batch axes) and a
small immutable pytree :class:`Quaternion` over them. Everything is
jittable, vmappable and differentiable; at the identity and at an angle of
pi no kernel returns NaN, in value or in gradient (see ``_safe_norm``).

Rotation convention: the unit quaternion ``cos(t) + n sin(t)`` rotates a
vector by ``2t`` about ``n``, counter-clockwise seen from the tip of ``n``
(active, right-handed), by the sandwich ``q v q*`` (eq. 11).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from isp_jax.algebra.element import Element

__all__ = [
    "Quaternion",
    "qmul",
    "qconj",
    "qnorm",
    "qinv",
    "qnormalize",
    "qrotate",
    "qexp",
    "qlog",
    "from_axis_angle",
    "as_axis_angle",
    "from_rotvec",
    "as_rotvec",
    "from_matrix",
    "as_matrix",
    "pure",
]


def _float(x: ArrayLike) -> Array:
    """``x`` as a JAX array of a floating dtype (integers become the default float).

    Float inputs keep their dtype; integer or boolean inputs (``[1, 0, 0, 0]``)
    are promoted so that ``finfo`` and the trigonometric kernels accept them.
    """
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        x = x.astype(jnp.result_type(float))
    return x


def _eps(x: Array) -> float:
    # Below this squared size a vector is treated as zero: far under any
    # arcsecond-scale angle (~5e-6 rad -> 2.5e-11 squared) in float64.
    return float(jnp.finfo(x.dtype).eps) ** 2


def _safe_norm(v: Array) -> tuple[Array, Array]:
    """|v| over the last axis and a mask of 'v is (numerically) zero'.

    The double ``where`` keeps reverse-mode gradients finite at v = 0: sqrt is
    only ever evaluated at a positive argument (jaxlie's "safe where").
    """
    sq = jnp.sum(v * v, axis=-1)
    small = sq < _eps(v)
    return jnp.sqrt(jnp.where(small, 1.0, sq)), small


def pure(v: ArrayLike) -> Array:
    """The pure quaternion ``0 + v`` of a vector ``v`` of shape ``(..., 3)`` (eq. 4)."""
    v = _float(v)
    return jnp.concatenate([jnp.zeros_like(v[..., :1]), v], axis=-1)


def _components(x: Array, n: int) -> tuple:
    return tuple(x[..., i] for i in range(n))


def qmul(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product ``p q`` (eq. 3): ``p0 q0 - p.q + p0 q + q0 p + p x q``
    (:func:`qmul_parts` per component)."""
    p, q = _float(p), _float(q)
    return jnp.stack(qmul_parts(_components(p, 4), _components(q, 4)), axis=-1)


# --- the algebra on components: a quaternion as a tuple (w, x, y, z), a vector as (x, y, z)
#
# Each formula is written once, here, on components; the (..., 4) kernels stack their
# results. A component may be an array, a Python number, or the runtime's exact zero
# ``ZERO`` (isp_jax.runtime.fusion), which the exact chain (isp_jax.models.chain) passes
# where a component is known to be zero (the nominal joint axes are lab axes): products
# with it are never traced. Not in ``__all__``: these take tuples, not ``(..., 4)`` arrays.


def _sum(terms):
    """``terms[0] + terms[1] + ...`` (no leading 0, so a sum of ``ZERO`` s stays ``ZERO``)."""
    return functools.reduce(lambda a, b: a + b, terms)


def qmul_parts(p: tuple, q: tuple) -> tuple:
    """The Hamilton product (eq. 3) by the rules ``i² = j² = k² = -1``, ``ij = k``,
    ``jk = i``, ``ki = j`` of eq. 1."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def cross_parts(a: tuple, b: tuple) -> tuple:
    """``a x b``."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def qrotate_parts(q: tuple, v: tuple) -> tuple:
    """``q v q*`` (eq. 11) for unit ``q``, expanded: ``v + 2w (u x v) + 2 u x (u x v)``."""
    w, u = q[0], q[1:]
    t = tuple(2.0 * c for c in cross_parts(u, v))
    ut = cross_parts(u, t)
    return tuple(v[i] + w * t[i] + ut[i] for i in range(3))


def _sinc_cos(sq: Array) -> tuple[Array, Array]:
    """``(sin|t|/|t|, cos|t|)`` from ``sq = |t|²``, with the Taylor form near 0 (no 0/0)."""
    small = sq < _eps(sq)
    angle = jnp.sqrt(jnp.where(small, 1.0, sq))
    sinc = jnp.where(small, 1.0 - sq / 6.0, jnp.sin(angle) / angle)
    return sinc, jnp.where(small, 1.0 - sq / 2.0, jnp.cos(angle))


def rotate_axis_parts(axis: tuple, tilt: tuple) -> tuple:
    """The lab axis ``e`` turned by the rotation vector ``tilt`` perpendicular to it.

    Rodrigues' formula with ``tilt · e = 0``: ``e cos|t| + (t x e) sin|t|/|t|`` (equal to
    ``qrotate(from_rotvec(tilt), e)``); ``e`` is a unit lab axis, e.g. ``(ZERO, ZERO, 1.0)``.
    """
    sinc, cos = _sinc_cos(_sum([c * c for c in tilt]))
    cross = cross_parts(tilt, axis)
    return tuple(cos if e == 1.0 else sinc * c for e, c in zip(axis, cross, strict=True))


def from_axis_angle_parts(axis: tuple, angle: Array) -> tuple:
    """``cos(angle/2) + a sin(angle/2)`` for a unit ``axis`` (eq. 10)."""
    half = 0.5 * angle
    return from_axis_cos_sin_parts(axis, jnp.cos(half), jnp.sin(half))


def from_axis_cos_sin_parts(axis: tuple, cos_half: Array, sin_half: Array) -> tuple:
    """Eq. 10 from the half angle's cosine and sine: ``(cos θ/2, a sin θ/2)``."""
    return (cos_half, *(sin_half * a for a in axis))


def from_rotvec_parts(rotvec: tuple) -> tuple:
    """The exponential map of a rotation vector ``t``: ``cos(θ/2) + t sin(θ/2)/θ``, θ = |t|
    (the Taylor forms near 0: no 0/0)."""
    sq = _sum([c * c for c in rotvec])
    small = sq < _eps(sq)
    angle = jnp.sqrt(jnp.where(small, 1.0, sq))
    ratio = jnp.where(small, 0.5 - sq / 48.0, jnp.sin(0.5 * angle) / angle)
    w = jnp.where(small, 1.0 - sq / 8.0, jnp.cos(0.5 * angle))
    return (w, *(ratio * c for c in rotvec))


def qconj(q: ArrayLike) -> Array:
    """Conjugate ``q* = q0 - q`` (eq. 6)."""
    q = _float(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def qnorm(q: ArrayLike) -> Array:
    """Norm ``sqrt(q0^2 + |q|^2)`` (eq. 5), exact down to the smallest float.

    Only an exactly zero ``q`` takes the safe branch (value 0, gradient 0):
    unlike a direction, the norm itself must never be rounded to zero.
    """
    q = _float(q)
    sq = jnp.sum(q * q, axis=-1)
    zero = sq == 0
    return jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, sq)))


def qinv(q: ArrayLike) -> Array:
    """Inverse ``q* / |q|^2`` (from eq. 6)."""
    q = _float(q)
    return qconj(q) / jnp.sum(q * q, axis=-1, keepdims=True)


def qnormalize(q: ArrayLike) -> Array:
    """``q / |q|``."""
    q = _float(q)
    return q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))


def qrotate(q: ArrayLike, v: ArrayLike) -> Array:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q``: ``q v q*`` (eq. 11),
    evaluated in the expanded form of :func:`qrotate_parts`."""
    q, v = _float(q), _float(v)
    return jnp.stack(qrotate_parts(_components(q, 4), _components(v, 3)), axis=-1)


def from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """``cos(angle/2) + n sin(angle/2)`` for a unit ``axis`` (eq. 10, 2θ = angle)."""
    axis, angle = _float(axis), _float(angle)
    half = 0.5 * angle[..., None]
    w = jnp.cos(half)
    return jnp.concatenate([w, jnp.sin(half) * axis], axis=-1)


def as_axis_angle(q: ArrayLike) -> tuple[Array, Array]:
    """Unit axis and angle in ``[0, pi]`` of a unit quaternion (eq. 9).

    At the identity the axis is undefined; ``(1, 0, 0)`` is returned there.
    The double cover is resolved by taking ``w >= 0``.
    """
    q = _float(q)
    q = jnp.where(q[..., :1] < 0, -q, q)
    s, small = _safe_norm(q[..., 1:])
    angle = 2.0 * jnp.arctan2(jnp.where(small, 0.0, s), q[..., 0])
    ex = jnp.zeros_like(q[..., 1:]).at[..., 0].set(1.0)
    axis = jnp.where(small[..., None], ex, q[..., 1:] / s[..., None])
    return axis, angle


def from_rotvec(rotvec: ArrayLike) -> Array:
    """Exponential map: rotation vector (axis times angle, rad) to quaternion
    (:func:`from_rotvec_parts`)."""
    rotvec = _float(rotvec)
    return jnp.stack(from_rotvec_parts(_components(rotvec, 3)), axis=-1)


def as_rotvec(q: ArrayLike) -> Array:
    """Logarithm map: unit quaternion to rotation vector with angle in ``[0, pi]``."""
    q = _float(q)
    q = jnp.where(q[..., :1] < 0, -q, q)
    s, small = _safe_norm(q[..., 1:])
    w = q[..., 0]
    angle = 2.0 * jnp.arctan2(jnp.where(small, 1.0, s), w)
    # angle / s -> 2/w (1 + ...) near the identity (Taylor in s). The inner
    # ``where`` keeps 2/w finite at w = 0 (angle pi), where that branch is
    # not taken: otherwise reverse mode multiplies its inf by 0 and gets NaN.
    ratio = jnp.where(small, 2.0 / jnp.where(small, w, 1.0), angle / s)
    return ratio[..., None] * q[..., 1:]


def qexp(q: ArrayLike) -> Array:
    """Quaternion exponential ``e^w (cos|v| + v/|v| sin|v|)``, safe at ``v = 0``."""
    q = _float(q)
    v = q[..., 1:]
    n, small = _safe_norm(v)
    sinc = jnp.where(small, 1.0 - jnp.sum(v * v, -1) / 6.0, jnp.sin(n) / n)
    ew = jnp.exp(q[..., :1])
    return ew * jnp.concatenate(
        [jnp.cos(jnp.where(small, 0.0, n))[..., None], sinc[..., None] * v], axis=-1
    )


def qlog(q: ArrayLike) -> Array:
    """Quaternion logarithm ``ln|q| + n theta`` of the polar form (eq. 9), safe at ``v = 0``.

    ``theta = atan2(|v|, w)`` lies in ``[0, pi]``. On the negative real axis
    (``v = 0``, ``w < 0``: a rotation by 2 pi) the direction ``n`` is undefined;
    the vector part returned there is ``v / w``, i.e. zero for ``v = 0``.
    """
    q = _float(q)
    v = q[..., 1:]
    n, small = _safe_norm(v)
    r = jnp.sqrt(jnp.sum(q * q, axis=-1))
    theta = jnp.arctan2(jnp.where(small, 0.0, n), q[..., 0])
    w_safe = jnp.where(small, q[..., 0], 1.0)  # 1/w unused (and inf) at w = 0: angle pi
    ratio = jnp.where(small, 1.0 / w_safe, theta / n)
    return jnp.concatenate([jnp.log(r)[..., None], ratio[..., None] * v], axis=-1)


def as_matrix(q: ArrayLike) -> Array:
    """Rotation matrix ``R`` with ``R v == q v q*`` for unit ``q``, shape ``(..., 3, 3)``."""
    q = _float(q)
    w, x, y, z = (q[..., i] for i in range(4))
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def from_matrix(m: ArrayLike) -> Array:
    """Unit quaternion (``w >= 0``) of a rotation matrix (Shepperd's method).

    All four candidate solutions are formed and the numerically largest one
    is selected, so no branch divides by a small number.
    """
    m = _float(m)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            jnp.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    diag = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = qnormalize(q)
    return jnp.where(q[..., :1] < 0, -q, q)


class Quaternion(Element):
    """An immutable batch of quaternions ``wxyz`` of shape ``(*batch, 4)``.

    ``P * Q`` is the Hamilton product (eq. 3), ``s * Q`` scales,
    ``Q.rotate(v)`` is eq. 11. Indexing slices the batch axes.
    """

    __slots__ = ("wxyz",)
    wxyz: Array

    def __init__(self, wxyz: ArrayLike):
        wxyz = jnp.asarray(wxyz)
        if wxyz.ndim < 1 or wxyz.shape[-1] != 4:
            raise ValueError(f"Quaternion wxyz must have shape (..., 4); got {wxyz.shape}")
        if not jnp.issubdtype(wxyz.dtype, jnp.floating):
            wxyz = wxyz.astype(float)
        self._set(wxyz)

    # constructors
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] = ()) -> Quaternion:
        return cls(jnp.zeros((*batch_shape, 4)).at[..., 0].set(1.0))

    @classmethod
    def from_axis_angle(cls, axis: ArrayLike, angle_rad: ArrayLike) -> Quaternion:
        return cls(from_axis_angle(axis, angle_rad))

    @classmethod
    def from_rotvec(cls, rotvec_rad: ArrayLike) -> Quaternion:
        return cls(from_rotvec(rotvec_rad))

    @classmethod
    def from_matrix(cls, matrix: ArrayLike) -> Quaternion:
        return cls(from_matrix(matrix))

    @classmethod
    def from_vector(cls, v: ArrayLike) -> Quaternion:
        """The pure quaternion ``0 + v`` (eq. 4)."""
        return cls(pure(v))

    # conversions
    def as_matrix(self) -> Array:
        return as_matrix(self.wxyz)

    def as_rotvec(self) -> Array:
        return as_rotvec(self.wxyz)

    def as_axis_angle(self) -> tuple[Array, Array]:
        return as_axis_angle(self.wxyz)

    # algebra
    @property
    def scalar(self) -> Array:
        return self.wxyz[..., 0]

    @property
    def vector(self) -> Array:
        return self.wxyz[..., 1:]

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.wxyz.shape[:-1]

    def conj(self) -> Quaternion:
        return Quaternion(qconj(self.wxyz))

    def norm(self) -> Array:
        return qnorm(self.wxyz)

    def inverse(self) -> Quaternion:
        return Quaternion(qinv(self.wxyz))

    def normalize(self) -> Quaternion:
        return Quaternion(qnormalize(self.wxyz))

    def exp(self) -> Quaternion:
        return Quaternion(qexp(self.wxyz))

    def log(self) -> Quaternion:
        return Quaternion(qlog(self.wxyz))

    def rotate(self, v: ArrayLike) -> Array:
        return qrotate(self.wxyz, v)

    def __mul__(self, other):
        if isinstance(other, Quaternion):
            return Quaternion(qmul(self.wxyz, other.wxyz))
        if isinstance(other, Element):  # e.g. an Octonion: let it decide
            return NotImplemented
        return Quaternion(self.wxyz * jnp.asarray(other)[..., None])

    def __rmul__(self, other):
        if isinstance(other, Element):
            return NotImplemented
        return Quaternion(jnp.asarray(other)[..., None] * self.wxyz)

    def __neg__(self) -> Quaternion:
        return Quaternion(-self.wxyz)

    def __add__(self, other: Quaternion) -> Quaternion:
        return Quaternion(self.wxyz + other.wxyz)

    def __sub__(self, other: Quaternion) -> Quaternion:
        return Quaternion(self.wxyz - other.wxyz)

    def __getitem__(self, index) -> Quaternion:
        index = index if isinstance(index, tuple) else (index,)
        return Quaternion(self.wxyz[(*index, slice(None))])
