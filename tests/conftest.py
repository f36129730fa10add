"""Test configuration: float64 on, warnings are errors (pyproject), seeded keys.

JAX's persistent compilation cache is on for the suite (folder
``.pytest_cache/jax-compile``, or ``$ISP_JAX_TEST_CACHE_DIR``; ``off`` disables
it; the kept programs of isp_jax.runtime.kept only where a test asks for them): most
of the suite's time is XLA compiling the same kinematic chain in both xdist workers,
and a second run skips it.

Nothing lands outside the checkout: IPython and Jupyter (the notebooks' kernels) keep
their profile and runtime files in ``.pytest_cache/ipython`` and
``.pytest_cache/jupyter-runtime`` (not ``~/.ipython``), unless the environment names
other folders.
"""

import os
from pathlib import Path

_cache = os.environ.get(
    "ISP_JAX_TEST_CACHE_DIR", str(Path(__file__).parent.parent / ".pytest_cache" / "jax-compile")
)
# read by `import isp_jax` (the library's default compile cache) and by the CLI under test
os.environ["ISP_JAX_CACHE_DIR"] = _cache
_scratch = Path(__file__).parent.parent / ".pytest_cache"
# IPython warns (an error here) when its folder's parent is missing: on a fresh clone whose
# compile cache is elsewhere, nothing has created .pytest_cache before the notebooks run
_scratch.mkdir(exist_ok=True)
os.environ.setdefault("IPYTHONDIR", str(_scratch / "ipython"))
os.environ.setdefault("JUPYTER_RUNTIME_DIR", str(_scratch / "jupyter-runtime"))

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import isp_jax  # noqa: E402, F401  (turns float64 and the compile cache on)
from isp_jax.runtime.kept import disable_program_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)
# in-process tests trace their programs; tests/test_program_cache.py keeps them itself
disable_program_cache()


@pytest.fixture
def rng():
    return np.random.default_rng(20161771)


@pytest.fixture
def key():
    return jax.random.key(20161771)
