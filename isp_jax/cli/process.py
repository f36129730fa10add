"""What the ``isp-jax`` process does that a library call does not, in one place.

Both apply only to the console script and ``python -m isp_jax`` (:func:`isp_jax.cli.run`):
:func:`isp_jax.cli.main`, called in-process (tests, notebooks, the library's users), leaves
the collector and the interpreter's exit alone.

- :data:`GC_THRESHOLDS`: the cyclic garbage collector runs less often while the command
  runs. JAX's tracing and emcee's steps allocate many short-lived objects, and the default
  collections over the process's objects are a noticeable part of a warm command;
  peak memory did not grow (``experiments/bench.py`` measures the commands).
- :data:`BLAS_THREADS`: numpy's and scipy's OpenBLAS start with one thread (unless the
  environment sets ``OPENBLAS_NUM_THREADS``). The package's numpy linear algebra is small
  matrices (a run's design, a model's covariance), where OpenBLAS's threads do not help;
  its idle threads spin for a while after it loads and after each threaded call, which
  cost a pointing fit more CPU than its arithmetic. JAX's programs run on XLA's own
  threads; :func:`~isp_jax.runtime.blas_threads.single_blas_thread` does the same for one
  block in a library call.
- :func:`exit_promptly`: the process ends once the exit handlers registered while the
  command ran have run (temporary folders go) and the streams
  are flushed, skipping the interpreter's teardown and the handlers registered before
  the command started (freeing JAX's runtime and its loaded executables). Every output is
  written, renamed into place and closed before the command returns.
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import os
import sys
from typing import NoReturn

__all__ = ["GC_THRESHOLDS", "BLAS_THREADS", "start_command_process", "exit_promptly"]

#: the cyclic garbage collector's thresholds while the command runs (Python's: 700, 10, 10)
GC_THRESHOLDS = (100_000, 50, 50)

#: OpenBLAS's thread count in the command's process (read when numpy first loads it)
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1"}

#: the exit code :func:`exit_promptly` ends with; None: an ordinary exit
_EXIT_CODE: list[int | None] = [None]
_ARMED: list[bool] = [False]


def start_command_process() -> None:
    """Before the command runs: the collector at :data:`GC_THRESHOLDS`, OpenBLAS at
    :data:`BLAS_THREADS` (before numpy is imported; a value the environment sets is kept),
    and the prompt exit armed (its handler registered now, so it runs after every handler
    the command registers: :mod:`atexit` runs them last registered first)."""
    gc.set_threshold(*GC_THRESHOLDS)
    for name, value in BLAS_THREADS.items():
        os.environ.setdefault(name, value)
    if not _ARMED[0]:
        atexit.register(_end_without_teardown)
        _ARMED[0] = True


def _end_without_teardown() -> None:
    code = _EXIT_CODE[0]
    if code is None:  # the process ends otherwise (an uncaught error): the usual teardown
        return
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a closed pipe: nothing left to say
            stream.flush()
    os._exit(code)


def exit_promptly(code: int) -> NoReturn:
    """End the process with ``code``: the exit handlers registered since
    :func:`start_command_process` run, the streams are flushed, the rest of the
    interpreter's teardown is skipped (an ordinary exit when it was not started)."""
    _EXIT_CODE[0] = int(code)
    sys.exit(int(code))
