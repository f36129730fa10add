"""The engine: the solver registry, and result codes read through optimistix's public API."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from helpers import generic_problem

import isp_jax.fitting
from isp_jax.errors import InputError
from isp_jax.fitting import SOLVERS, fit
from isp_jax.fitting.engine import (
    FIXED_GN,
    RESULT_NAMES,
    check_solver,
    result_index,
    result_message,
    result_messages,
    succeeded,
)


def test_result_names_are_every_member_of_optx_results_once():
    items = [getattr(optx.RESULTS, n) for n in RESULT_NAMES]
    assert len(items) == len(optx.RESULTS)
    for i, a in enumerate(items):
        assert [bool(a == b) for b in items] == [i == j for j in range(len(items))]


def test_a_kept_solve_gives_its_result_by_name_read_as_the_item():
    """What a kept program returns (a position in RESULT_NAMES) reads back as the item's
    name: the same verdict, message and index as the optimistix item."""
    from isp_jax.fitting.engine import _restored

    for i, name in enumerate(RESULT_NAMES):
        by_name = _restored({"result_index": np.asarray(i)})["result"]
        item = getattr(optx.RESULTS, name)
        for given in (by_name, np.asarray(by_name)):  # also after jax.tree.map(np.asarray)
            assert bool(succeeded(given)) == bool(succeeded(item)) == (name == "successful")
            assert result_message(given) == result_message(item)
            assert int(result_index(given)) == i == int(result_index(item))
    with pytest.raises(RuntimeError, match="RESULT_NAMES"):
        _restored({"result_index": np.asarray(-1)})


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_a_kept_fit_program_runs_without_optimistix(tmp_path):
    """A second process's fit (its program kept) does not import optimistix."""
    import subprocess
    import sys

    script = (
        "import sys, isp_jax; "
        "p = isp_jax.build_problem(isp_jax.read_grid(isp_jax.example_grid_path())); "
        "r = isp_jax.fit(p); print(r.converged, r.message, 'optimistix' in sys.modules)"
    )
    env = {**__import__("os").environ, "ISP_JAX_CACHE_DIR": str(tmp_path / "cache")}
    said = []
    for _ in ("first", "second"):
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              env=env, timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        said.append(proc.stdout.split()[-3:])
    assert said == [["True", "converged", "True"], ["True", "converged", "False"]]


def test_batched_messages_come_from_comparing_with_each_member():
    def pick(x):
        r = optx.RESULTS
        return r.where(x > 0, r.successful, r.where(x < 0, r.nonlinear_divergence, r.singular))

    result = jax.tree.map(np.asarray, jax.jit(jax.vmap(pick))(jnp.array([1.0, -1.0, 0.0])))
    assert succeeded(result).tolist() == [True, False, False]
    assert result_messages(result) == (
        "converged",
        optx.RESULTS[optx.RESULTS.nonlinear_divergence],
        optx.RESULTS[optx.RESULTS.singular],
    )
    assert result_message(jax.jit(pick)(1.0)) == "converged"


def test_a_fit_that_runs_out_of_steps_has_optimistix_message(rng):
    result = fit(generic_problem(rng), max_steps=1)
    expected = optx.RESULTS[optx.RESULTS.nonlinear_max_steps_reached]
    # optimistix's words, its remedy naming the Python option and the command line's
    expected = expected.replace("`max_steps`", "max_steps (the command line's --max-steps)")
    assert not result.converged and result.message == expected


def test_the_package_reads_no_private_optimistix_field():
    for path in Path(isp_jax.fitting.__file__).parent.glob("*.py"):
        text = path.read_text()
        assert "._value" not in text and "_index_to_message" not in text, path.name


def test_solver_registry_builds_each_solver_and_names_them_in_errors():
    assert set(SOLVERS) == {"lm", "gauss_newton", "dogleg"}
    for solver in SOLVERS.values():
        assert isinstance(solver.make(rtol=1e-8, atol=1e-8), optx.AbstractLeastSquaresSolver)
        assert solver.help
    with pytest.raises(InputError, match="dogleg.*gauss_newton.*lm"):
        check_solver("newton")
    with pytest.raises(InputError, match="solver"):
        check_solver(FIXED_GN)
    check_solver(FIXED_GN, batch=True)
