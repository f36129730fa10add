"""Which tests compile what on a cold cache: programs compiled and their compile CPU, per
test and per file (the fast suite's cold-clone time is mostly this).

    python experiments/compile_census.py [PYTEST ARGS]   # default: the fast suite
    python experiments/compile_census.py tests/test_eta.py --top 10

Runs pytest in one process (``-n 0``, file order) with an empty compile cache, and logs
every XLA compile request of that process and of those it starts with its PYTHONPATH: a
``sitecustomize`` hook wraps ``jax._src.compiler.compile_or_get_cached`` (JAX's private
module: if it moves, the hook logs nothing and says so). A request that misses the
persistent cache is a compile; its CPU is the process's CPU during the call. Each is
charged to the test running when it started (a module fixture: to its first test). Xdist
workers share the disk cache, so the cold suite compiles each distinct program once, as
here.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

HOOK = """
import json, os, sys, threading, time
_LOG = os.environ.get("CENSUS_COMPILES")
if _LOG:
    import importlib.abc, importlib.machinery
    _state = threading.local()

    def _patch(compiler):
        read, compile_ = compiler._cache_read, compiler.compile_or_get_cached

        def _cache_read(module_name, cache_key, *args, **kwargs):
            out = read(module_name, cache_key, *args, **kwargs)
            _state.hit = out[0] is not None
            return out

        def compile_or_get_cached(backend, computation, *args, **kwargs):
            _state.hit = None
            cpu, wall = time.process_time(), time.monotonic()
            out = compile_(backend, computation, *args, **kwargs)
            from jax._src.lib.mlir import ir
            name = ir.StringAttr(computation.operation.attributes["sym_name"]).value
            record = {"t": time.time(), "pid": os.getpid(), "name": name, "hit": _state.hit,
                      "cpu": time.process_time() - cpu, "wall": time.monotonic() - wall}
            with open(_LOG, "a") as f:
                f.write(json.dumps(record) + "\\n")
            return out

        compiler._cache_read, compiler.compile_or_get_cached = _cache_read, compile_or_get_cached

    class _Loader(importlib.abc.Loader):
        def __init__(self, inner):
            self.inner = inner
        def create_module(self, spec):
            return self.inner.create_module(spec)
        def exec_module(self, module):
            self.inner.exec_module(module)
            _patch(module)

    class _Finder(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name != "jax._src.compiler":
                return None
            sys.meta_path.remove(self)
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is not None:
                spec.loader = _Loader(spec.loader)
            return spec

    sys.meta_path.insert(0, _Finder())
"""

PLUGIN = """
import json, os, time

def pytest_runtest_logstart(nodeid, location):
    with open(os.environ["CENSUS_TESTS"], "a") as f:
        f.write(json.dumps({"t": time.time(), "test": nodeid}) + "\\n")
"""


def census(compiles: Path, tests: Path, log: Path | None = None) -> tuple[dict, dict, dict]:
    """Per test and per file: [programs compiled, their CPU seconds]; and the totals. With
    ``log``, every compile is also written there (JSON lines: program, CPU s, test)."""
    starts = [json.loads(line) for line in tests.read_text().splitlines()]
    times = [s["t"] for s in starts]
    per_test = collections.defaultdict(lambda: [0, 0.0])
    totals = collections.Counter()
    rows = []
    for line in compiles.read_text().splitlines() if compiles.exists() else []:
        c = json.loads(line)
        kind = {False: "compiled", True: "cache hits", None: "uncached"}[c["hit"]]
        totals[kind] += 1
        totals[kind + " cpu s"] += c["cpu"]
        if c["hit"] is False:
            i = bisect.bisect_right(times, c["t"]) - 1
            test = starts[i]["test"] if i >= 0 else "(collection)"
            per_test[test][0] += 1
            per_test[test][1] += c["cpu"]
            rows.append({"name": c["name"], "cpu": round(c["cpu"], 4), "test": test})
    if log is not None:
        log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    per_file = collections.defaultdict(lambda: [0, 0.0])
    for test, (n, cpu) in per_test.items():
        per_file[test.split("::")[0]][0] += n
        per_file[test.split("::")[0]][1] += cpu
    return per_test, per_file, totals


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--top", type=int, default=15, help="rows per table")
    parser.add_argument("--log", type=Path, help="write every compile (program, CPU s, test) here")
    args, pytest_args = parser.parse_known_args()
    with tempfile.TemporaryDirectory(prefix="compile-census-") as tmp:
        tmp = Path(tmp)
        (tmp / "sitecustomize.py").write_text(HOOK)
        (tmp / "census_plugin.py").write_text(PLUGIN)
        compiles, tests = tmp / "compiles.jsonl", tmp / "tests.jsonl"
        path = os.pathsep.join([str(tmp), str(ROOT), os.environ.get("PYTHONPATH", "")])
        env = os.environ | {
            "PYTHONPATH": path,
            "ISP_JAX_TEST_CACHE_DIR": str(tmp / "cache"),  # empty: a fresh clone's first run
            "CENSUS_COMPILES": str(compiles),
            "CENSUS_TESTS": str(tests),
        }
        command = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:randomly",
                   "-p", "census_plugin", *pytest_args]  # fmt: skip
        code = subprocess.call(command, cwd=ROOT, env=env)
        per_test, per_file, totals = census(compiles, tests, args.log)
    if not totals:
        print("no compile was logged: jax._src.compiler has changed; update HOOK")
        return 1
    for kind in ("compiled", "cache hits", "uncached"):
        print(f"{kind}: {totals[kind]} programs, {totals[kind + ' cpu s']:.1f} s CPU")
    for title, table in (("files", per_file), ("tests", per_test)):
        print(f"\n{title} by compile CPU (programs compiled, CPU s)")
        for name, (n, cpu) in sorted(table.items(), key=lambda kv: -kv[1][1])[: args.top]:
            print(f"{cpu:7.1f} s {n:5d}  {name}")
    return code


if __name__ == "__main__":
    sys.exit(main())
