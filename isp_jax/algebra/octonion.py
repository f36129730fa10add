"""Octonions as pairs of quaternions ``a + b l`` (paper eqs 18-19, Table 1).

Stored in the paper's basis order ``(1, i, j, k, l, il, jl, kl)``: the first
four coefficients are the quaternion ``a``, the last four ``b``. The product
is the Cayley-Dickson rule that reproduces Table 1 (docs/paper_errata.md)::

    (a + b l)(c + d l) = (a c - d* b) + (d a + b c*) l

The product is **not associative**: ``(ij)l = kl`` but ``i(jl) = -kl``.
This module therefore only ever multiplies two factors; a product of three
or more is written by the caller with its brackets, as the paper writes
``(Q O) Q*``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from isp_jax.algebra.element import Element
from isp_jax.algebra.quaternion import Quaternion, _float, pure, qconj, qmul

__all__ = [
    "Octonion",
    "omul",
    "oconj",
    "onorm",
    "oinv",
    "from_quaternions",
    "as_quaternions",
    "pure_octonion",
    "mirror_octonion",
    "BASIS_NAMES",
]

BASIS_NAMES = ("1", "i", "j", "k", "l", "il", "jl", "kl")


def from_quaternions(a: ArrayLike, b: ArrayLike) -> Array:
    """The octonion ``a + b l`` from two quaternion arrays ``(..., 4)``."""
    a, b = jnp.broadcast_arrays(_float(a), _float(b))
    return jnp.concatenate([a, b], axis=-1)


def as_quaternions(o: ArrayLike) -> tuple[Array, Array]:
    """Split ``a + b l`` into ``(a, b)``."""
    o = _float(o)
    return o[..., :4], o[..., 4:]


def omul(x: ArrayLike, y: ArrayLike) -> Array:
    """Octonion product by the Cayley-Dickson rule (Table 1)."""
    a, b = as_quaternions(x)
    c, d = as_quaternions(y)
    first = qmul(a, c) - qmul(qconj(d), b)
    second = qmul(d, a) + qmul(b, qconj(c))
    return from_quaternions(first, second)


def oconj(o: ArrayLike) -> Array:
    """Conjugate ``(a + b l)* = a* - b l``: the scalar part kept, the rest negated."""
    o = _float(o)
    sign = jnp.array([1.0] + [-1.0] * 7, dtype=o.dtype)
    return o * sign


def onorm(o: ArrayLike) -> Array:
    """Norm ``sqrt(o o*)``: the Euclidean norm of the eight coefficients."""
    o = _float(o)
    sq = jnp.sum(o * o, axis=-1)
    small = sq == 0
    return jnp.where(small, 0.0, jnp.sqrt(jnp.where(small, 1.0, sq)))


def oinv(o: ArrayLike) -> Array:
    """Inverse ``o* / |o|^2`` (octonions form a division algebra)."""
    o = _float(o)
    return oconj(o) / jnp.sum(o * o, axis=-1, keepdims=True)


def pure_octonion(v: ArrayLike) -> Array:
    """The paper's pure octonion of a vector and its mirror image, ``O_p = p + p l``."""
    p = pure(v)
    return from_quaternions(p, p)


def mirror_octonion(v: ArrayLike) -> Array:
    """The mirror image ``p l`` of a vector ``p`` alone (``O_ry = jl`` for ``v = y``)."""
    p = pure(v)
    return from_quaternions(jnp.zeros_like(p), p)


class Octonion(Element):
    """An immutable batch of octonions ``coeffs`` of shape ``(*batch, 8)``.

    ``x * y`` is the (non-associative) octonion product; a
    :class:`~isp_jax.Quaternion` on either side is embedded as ``q + 0 l``,
    so the paper's sandwich reads ``(Q * O) * Q.conj()``.
    """

    __slots__ = ("coeffs",)
    coeffs: Array

    def __init__(self, coeffs: ArrayLike):
        coeffs = jnp.asarray(coeffs)
        if coeffs.ndim < 1 or coeffs.shape[-1] != 8:
            raise ValueError(f"Octonion coeffs must have shape (..., 8); got {coeffs.shape}")
        if not jnp.issubdtype(coeffs.dtype, jnp.floating):
            coeffs = coeffs.astype(float)
        self._set(coeffs)

    @classmethod
    def from_quaternions(cls, a: Quaternion | ArrayLike, b: Quaternion | ArrayLike) -> Octonion:
        a = a.wxyz if isinstance(a, Quaternion) else a
        b = b.wxyz if isinstance(b, Quaternion) else b
        return cls(from_quaternions(a, b))

    @classmethod
    def from_quaternion(cls, q: Quaternion | ArrayLike) -> Octonion:
        """Embed ``q`` as ``q + 0 l``."""
        q = q.wxyz if isinstance(q, Quaternion) else jnp.asarray(q)
        return cls(from_quaternions(q, jnp.zeros_like(q)))

    @classmethod
    def pure(cls, v: ArrayLike) -> Octonion:
        """``O_p = p + p l``: a vector together with its mirror image."""
        return cls(pure_octonion(v))

    @classmethod
    def mirror(cls, v: ArrayLike) -> Octonion:
        """The mirror image ``p l`` of a vector alone."""
        return cls(mirror_octonion(v))

    @classmethod
    def basis(cls, name: str) -> Octonion:
        """A basis element by its paper name: ``"1", "i", ..., "kl"``."""
        if name not in BASIS_NAMES:
            raise ValueError(f"unknown octonion basis {name!r}; expected one of {BASIS_NAMES}")
        return cls(jnp.eye(8)[BASIS_NAMES.index(name)])

    def as_quaternions(self) -> tuple[Quaternion, Quaternion]:
        a, b = as_quaternions(self.coeffs)
        return Quaternion(a), Quaternion(b)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.coeffs.shape[:-1]

    def conj(self) -> Octonion:
        return Octonion(oconj(self.coeffs))

    def norm(self) -> Array:
        return onorm(self.coeffs)

    def inverse(self) -> Octonion:
        return Octonion(oinv(self.coeffs))

    @staticmethod
    def _coerce(x) -> Array | None:
        if isinstance(x, Octonion):
            return x.coeffs
        if isinstance(x, Quaternion):
            return from_quaternions(x.wxyz, jnp.zeros_like(x.wxyz))
        return None

    def __mul__(self, other):
        o = self._coerce(other)
        if o is not None:
            return Octonion(omul(self.coeffs, o))
        return Octonion(self.coeffs * jnp.asarray(other)[..., None])

    def __rmul__(self, other):
        o = self._coerce(other)
        if o is not None:
            return Octonion(omul(o, self.coeffs))
        return Octonion(jnp.asarray(other)[..., None] * self.coeffs)

    def __neg__(self) -> Octonion:
        return Octonion(-self.coeffs)

    def __add__(self, other: Octonion) -> Octonion:
        return Octonion(self.coeffs + other.coeffs)

    def __sub__(self, other: Octonion) -> Octonion:
        return Octonion(self.coeffs - other.coeffs)

    def __getitem__(self, index) -> Octonion:
        index = index if isinstance(index, tuple) else (index,)
        return Octonion(self.coeffs[(*index, slice(None))])
