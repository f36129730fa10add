"""The float64 policy of ``isp_jax._float64``, each layer in a fresh interpreter.

1. ``import isp_jax`` turns on ``jax_enable_x64`` (JAX defaults to float32);
2. with ``ISP_JAX_NO_GLOBAL_X64=1`` the global flag stays off, and a function
   wrapped in ``isp_jax._float64.float64`` still computes in float64 and
   leaves the flag off afterwards.

The import has to happen in a new process: this test session already has
float64 on (``tests/conftest.py``).
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax._float64 import float64

DEFAULT_IMPORT = """
    import json
    import jax
    import jax.numpy as jnp
    before = jax.config.read("jax_enable_x64")
    import isp_jax
    q = isp_jax.Quaternion.from_rotvec(jnp.array([1e-9, 0.0, 0.0]))
    print(json.dumps({
        "before": before,
        "after": jax.config.read("jax_enable_x64"),
        "zeros": str(jnp.zeros(1).dtype),
        "quaternion": str(q.wxyz.dtype),
        "x": float(q.wxyz[1]),
    }))
"""

OPTED_OUT = """
    import json
    import jax
    import jax.numpy as jnp
    import isp_jax
    from isp_jax._float64 import float64
    from isp_jax.algebra.quaternion import from_rotvec

    @float64
    def arcsecond_rotation(rotvec):
        rotvec = jnp.asarray(rotvec, dtype=jnp.float64)
        return from_rotvec(rotvec), jnp.float64(1.0) + 1e-10, jnp.zeros(1).dtype

    after_import = jax.config.read("jax_enable_x64")
    q, sum_, zeros_inside = arcsecond_rotation([4.8e-6, 0.0, 1e-12])
    print(json.dumps({
        "after_import": after_import,
        "zeros_outside": str(jnp.zeros(1).dtype),
        "zeros_inside": str(zeros_inside),
        "q_dtype": str(q.dtype),
        "one_minus_w": 1.0 - float(q[0]),
        "one_plus_1e-10": float(sum_),
        "after_call": jax.config.read("jax_enable_x64"),
    }))
"""


def run_fresh(script: str, **env_changes) -> dict:
    """Run ``script`` in a new interpreter; it prints one JSON line."""
    env = {
        k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "ISP_JAX_NO_GLOBAL_X64")
    }
    env |= {"JAX_PLATFORMS": "cpu"} | env_changes
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_import_turns_float64_on():
    result = run_fresh(DEFAULT_IMPORT)
    assert result["before"] is False  # JAX's own default
    assert result["after"] is True
    assert result["zeros"] == "float64"
    assert result["quaternion"] == "float64"
    assert abs(result["x"] - 5e-10) < 1e-24  # float32 would be off by ~1e-17


def test_opt_out_keeps_the_flag_off_and_float64_wrapper_still_computes_in_float64():
    result = run_fresh(OPTED_OUT, ISP_JAX_NO_GLOBAL_X64="1")
    assert result["after_import"] is False
    assert result["zeros_outside"] == "float32"
    assert result["zeros_inside"] == "float64"
    assert result["q_dtype"] == "float64"
    # a 1-arcsecond rotation: 1 - cos(angle / 2) = 2.88e-12 is below float32's resolution at 1
    assert abs(result["one_minus_w"] - 4.8e-6**2 / 8) < 1e-16
    assert result["one_plus_1e-10"] == 1.0 + 1e-10  # float32 gives exactly 1.0
    assert result["after_call"] is False


def test_float64_wrapper_leaves_the_flag_on_when_it_was_on_and_keeps_the_name():
    @float64
    def ones_like(x):
        """Docstring kept."""
        return jnp.ones_like(x)

    assert jax.config.read("jax_enable_x64") is True
    assert ones_like(np.zeros(2)).dtype == jnp.float64
    assert jax.config.read("jax_enable_x64") is True
    assert ones_like.__name__ == "ones_like" and ones_like.__doc__ == "Docstring kept."


LAZY_IMPORT = """
    import json, sys
    import isp_jax
    imported = "jax" in sys.modules
    q = isp_jax.Quaternion.from_rotvec([1e-9, 0.0, 0.0])  # the first use imports JAX
    import jax
    import jax.numpy as jnp
    print(json.dumps({
        "jax_at_import": imported,
        "flag": jax.config.read("jax_enable_x64"),
        "cache": jax.config.jax_compilation_cache_dir,
        "zeros": str(jnp.zeros(1).dtype),
        "quaternion": str(q.wxyz.dtype),
        "x": float(q.wxyz[1]),
        "hook_left": any("after_import" in type(f).__module__ for f in sys.meta_path),
    }))
"""

#: every public entry point that computes with JAX, each its first use in the process
ENTRY_POINTS = """
    import json, sys
    import numpy as np
    import isp_jax
    assert "jax" not in sys.modules
    done = isp_jax.calibrate(RUN)  # the CLI's path: the first to import JAX
    grid = isp_jax.read_grid(isp_jax.example_grid_path())
    problem = isp_jax.build_problem(grid)
    fitted = isp_jax.fit(problem)
    stack = dict(problem.data) | {k: np.stack([np.asarray(problem.data[k])] * 2)
                                  for k in ("readout_az", "readout_el")}
    batch = isp_jax.fit_batch(problem, stack)
    setup = isp_jax.load_setup("paper")
    commands = {"turntable_az": np.array([0.3]), "turntable_el": np.array([0.2]),
                "platform_az": np.array([-0.3]), "platform_el": np.array([-0.2])}
    values = {
        "calibrate": done.fit.value,
        "fit": fitted.value, "fit_stderr": fitted.stderr, "fit_batch": batch.value,
        "eta": isp_jax.eta(0.3, 0.2), "eta_deg": isp_jax.eta_deg(30.0, 20.0),
        "readout": isp_jax.readout(setup, {}, commands)[0],
        "simulate_grid": isp_jax.simulate_grid(noise_arcsec=1.0, seed=1).readout_az,
        "pose_surface": isp_jax.pose_surface("eta", [0.0, 10.0], [5.0]),
        "sweep_points": isp_jax.sweep_points(lambda p: p * 2.0, np.ones(3))[0],
        "twist_angle": isp_jax.twist_angle(isp_jax.Quaternion.from_rotvec([0.0, 0.0, 1e-9]).wxyz,
                                           np.array([0.0, 0.0, 1.0])),
    }
    print(json.dumps({k: str(np.asarray(v).dtype) for k, v in values.items()}))
"""


def test_import_leaves_jax_unimported_and_its_first_import_turns_float64_and_caches_on(
    tmp_path,
):
    result = run_fresh(LAZY_IMPORT, ISP_JAX_CACHE_DIR=str(tmp_path))
    assert result["jax_at_import"] is False
    assert result["cache"] == str(tmp_path)
    assert result["flag"] is True
    assert result["zeros"] == "float64"
    assert result["quaternion"] == "float64"
    assert abs(result["x"] - 5e-10) < 1e-24  # float32 would be off by ~1e-17
    assert result["hook_left"] is False  # the finder went with the import it waited for


@pytest.mark.slow  # a fresh interpreter compiling a dozen programs
def test_every_public_jax_entry_point_computes_in_float64_after_a_lazy_import():
    run = Path(__file__).parent / "data" / "auxtel_20220406.dat"
    result = run_fresh(ENTRY_POINTS.replace("RUN", repr(str(run))), ISP_JAX_CACHE_DIR="off")
    assert result == {k: "float64" for k in result} and len(result) == 11
