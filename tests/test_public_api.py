"""The public surface: every name in ``isp_jax.__all__`` resolves, and the
function names that are also module names stay functions."""

import subprocess
import sys

import isp_jax


def test_every_public_name_resolves():
    missing = [name for name in isp_jax.__all__ if getattr(isp_jax, name, None) is None]
    assert missing == []


def test_fit_and_fit_batch_stay_functions_after_their_modules_are_imported():
    # regression: importing the submodule isp_jax.fit_batch used to replace the
    # package attribute isp_jax.fit_batch (a function) by the module
    code = (
        "import isp_jax.fit_batch, isp_jax.fit, isp_jax.bayes, isp_jax\n"
        "import types\n"
        "assert not isinstance(isp_jax.fit, types.ModuleType), isp_jax.fit\n"
        "assert not isinstance(isp_jax.fit_batch, types.ModuleType), isp_jax.fit_batch\n"
        "assert callable(isp_jax.fit) and callable(isp_jax.fit_batch)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
