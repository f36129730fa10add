"""The public surface: every name in ``isp_jax.__all__`` resolves, and the
function names that are also module names stay functions."""

import os
import subprocess
import sys

import isp_jax


def test_every_public_name_resolves():
    missing = [name for name in isp_jax.__all__ if getattr(isp_jax, name, None) is None]
    assert missing == []


def test_fit_and_fit_batch_stay_functions_after_their_modules_are_imported():
    # regression: importing the submodule isp_jax.fit_batch used to replace the
    # package attribute isp_jax.fit_batch (a function) by the module; the
    # fitting modules no longer share a name with a function
    code = (
        "import isp_jax.fitting.batch, isp_jax.fitting.single, isp_jax.bayes, isp_jax\n"
        "import types\n"
        "import isp_jax.fitting as fitting\n"
        "assert not isinstance(isp_jax.fit, types.ModuleType), isp_jax.fit\n"
        "assert not isinstance(isp_jax.fit_batch, types.ModuleType), isp_jax.fit_batch\n"
        "assert callable(isp_jax.fit) and callable(isp_jax.fit_batch)\n"
        "assert isp_jax.fit is fitting.fit is fitting.single.fit\n"
        "assert isp_jax.fit_batch is fitting.fit_batch is fitting.batch.fit_batch\n"
        "assert set(fitting.SOLVERS) == {'lm', 'gauss_newton', 'dogleg'}\n"
        "assert set(fitting.LOSSES) == {'huber', 'cauchy'}\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_isp_jax_stays_lazy():
    """``import isp_jax`` loads neither optimistix nor the fitting package; ``fit`` loads the
    fitting package, and optimistix comes with the first traced solve (the kept programs
    off, so that the solve is traced, not loaded; JAX's compile cache is the suite's)."""
    from isp_jax.runtime.persistent import cache_folder

    folder = cache_folder()  # the suite's (tests/conftest.py), None when it is off
    cache = (
        "" if folder is None else f"isp_jax.enable_compile_cache({str(folder)!r}, programs=False)\n"
    )
    code = (
        "import sys, isp_jax\n"
        "assert 'optimistix' not in sys.modules\n"
        "assert 'isp_jax.fitting' not in sys.modules\n"
        "from isp_jax import ARCSEC, wrap_angle\n"
        "import math\n"
        "assert ARCSEC == math.pi / 648000\n"
        "assert abs(float(wrap_angle(2.5 * math.pi)) - 0.5 * math.pi) < 1e-12\n"
        "assert 'optimistix' not in sys.modules\n"
        "isp_jax.fit\n"
        "assert 'isp_jax.fitting' in sys.modules and 'optimistix' not in sys.modules\n"
        f"{cache}"
        "from isp_jax.build import build_problem\n"
        "from isp_jax.data import example_grid_path, read_grid\n"
        "assert isp_jax.fit(build_problem(read_grid(example_grid_path()))).converged\n"
        "assert 'optimistix' in sys.modules\n"
    )
    env = {**os.environ, "ISP_JAX_CACHE_DIR": "off"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def test_pointing_sky_stats_stays_the_function_after_its_module_is_imported():
    """``from isp_jax.pointing import sky_stats`` is the function even once the module that
    defines it is imported (a submodule of the same name used to shadow it)."""
    import isp_jax.pointing.sky_statistics as module
    from isp_jax.pointing import sky_stats

    assert callable(sky_stats) and sky_stats is module.sky_stats
