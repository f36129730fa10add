"""``python -m isp_jax`` is the ``isp-jax`` command."""

from isp_jax.cli import run

run()
