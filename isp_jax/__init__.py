"""isp_jax: differentiable calibration of two-axis gimbals in JAX.

Importing the package turns on JAX's float64 (see ``isp_jax._float64`` for the
policy and how to opt out of the global switch).
"""

from isp_jax._float64 import enable_global_x64 as _enable_global_x64

_enable_global_x64()

from isp_jax.algebra import Octonion, Quaternion  # noqa: E402

__version__ = "0.1.0"

__all__ = ["Octonion", "Quaternion", "__version__"]
