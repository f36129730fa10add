"""The package's version, defined once (the root re-exports it; lower layers read it here,
not through ``import isp_jax``, which would load the whole public surface)."""

__version__ = "0.1.0"
