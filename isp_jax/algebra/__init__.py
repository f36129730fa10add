"""Quaternion and octonion algebra (paper eqs 1-19, Table 1)."""

from isp_jax.algebra.octonion import Octonion
from isp_jax.algebra.quaternion import Quaternion

__all__ = ["Octonion", "Quaternion"]
