"""``python -m isp_jax`` is the ``isp-jax`` command."""

import sys

from isp_jax.cli import main

sys.exit(main())
