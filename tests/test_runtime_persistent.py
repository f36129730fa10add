"""The compile caches kept across processes are on for library users (isp_jax.runtime.persistent).

Each test runs fresh Python processes: what a library user's second process finds is
read from JAX's own cache events (hits and misses of the persistent compilation cache)
and from the files in the folder, never from timings.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

#: a library user's script: a fit; prints the cache events and the kept programs used
_SCRIPT = """
import collections, json, sys
import jax
events = collections.Counter()
jax.monitoring.register_event_listener(lambda name, **kw: events.update([name]))
import isp_jax
from isp_jax.runtime import kept
traced = []
real_export = kept._export
kept._export = lambda *a: traced.append(1) or real_export(*a)
problem = isp_jax.build_problem(isp_jax.read_grid(isp_jax.example_grid_path()))
result = isp_jax.fit(problem)
print(json.dumps({
    "converged": bool(result.converged), "value": [float(v) for v in result.value],
    "hits": events["/jax/compilation_cache/cache_hits"],
    "misses": events["/jax/compilation_cache/cache_misses"],
    "exported": len(traced), "folder": jax.config.jax_compilation_cache_dir,
}))
"""


def _python(script: str, env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        env=os.environ | env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _run(folder) -> dict:
    proc = _python(_SCRIPT, {"ISP_JAX_CACHE_DIR": str(folder)})
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_a_second_library_process_loads_what_the_first_compiled(tmp_path):
    folder = tmp_path / "cache"
    first = _run(folder)
    assert first["converged"] and first["folder"] == str(folder)
    assert first["misses"] > 0 and first["exported"] >= 1  # compiled, traced and kept
    entries = {p.name for p in folder.iterdir() if p.is_file()}
    kept = sorted((folder / "exported").glob("*.pkl"))
    assert entries and kept

    second = _run(folder)
    assert second["converged"]
    assert second["misses"] == 0 and second["hits"] > 0  # nothing compiled again
    assert second["exported"] == 0  # nothing traced and exported again
    assert second["value"] == pytest.approx(first["value"], rel=1e-9, abs=1e-9)
    assert sorted((folder / "exported").glob("*.pkl")) == kept


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_off_in_the_environment_uses_no_cache(tmp_path):
    proc = _python(_SCRIPT, {"ISP_JAX_CACHE_DIR": "off", "HOME": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr
    said = json.loads(proc.stdout.strip().splitlines()[-1])
    assert said["folder"] is None and said["hits"] == 0 and said["exported"] == 0
    assert said["converged"]
    assert not (tmp_path / ".cache").exists()


def test_the_switch_from_python_turns_both_caches_off_and_on(tmp_path):
    script = """
import sys
from pathlib import Path
import jax, jax.numpy as jnp
import isp_jax
folder = Path(sys.argv[1])
assert isp_jax.enable_compile_cache(folder) == folder
jax.jit(lambda x: jnp.sin(x) * 3.0)(jnp.ones(3)).block_until_ready()
print(len([p for p in folder.iterdir() if p.is_file()]))
isp_jax.disable_compile_cache()
jax.jit(lambda x: jnp.cos(x) * 5.0)(jnp.ones(7)).block_until_ready()
print(len([p for p in folder.iterdir() if p.is_file()]))
"""
    folder = tmp_path / "chosen"
    proc = _python(script, {"ISP_JAX_CACHE_DIR": "off"}, str(folder))
    assert proc.returncode == 0, proc.stderr
    on, off = (int(n) for n in proc.stdout.split()[-2:])
    assert on >= 1 and off == on  # the program compiled after the switch was not written


def test_an_unwritable_folder_that_was_asked_for_warns_and_runs(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    script = "import isp_jax, jax; print(jax.config.jax_compilation_cache_dir)"
    proc = _python(script, {"ISP_JAX_CACHE_DIR": str(blocker / "cache")})
    assert proc.returncode == 0, proc.stderr
    assert "cannot be written" in proc.stderr and "ISP_JAX_CACHE_DIR=off" in proc.stderr
    assert proc.stdout.split()[-1] == "None"


def test_the_default_folder_follows_xdg_cache_home(monkeypatch, tmp_path):
    """No ``$ISP_JAX_CACHE_DIR``: the platform's cache folder, ``$XDG_CACHE_HOME`` (a
    relative one is invalid by the XDG rules and ignored), else ``~/.cache``."""
    from pathlib import Path

    from isp_jax.runtime.persistent import cache_folder

    monkeypatch.delenv("ISP_JAX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_folder() == tmp_path / "isp_jax" / "jax"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")
    assert cache_folder() == Path.home() / ".cache" / "isp_jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_folder() == Path.home() / ".cache" / "isp_jax" / "jax"
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")
    assert cache_folder() is None
