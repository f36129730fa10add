"""Figures drawn off the critical path: worker processes that call plotting functions.

The matplotlib figures of a grid's fit (:mod:`isp_jax.report.plot_grid`) are drawn here;
a pointing run's figures, and every fit's correlation and envelope figures, are SVG
drawn in the command's process (:mod:`isp_jax.report.svg`), so a pointing fit starts no
worker. ``isp-jax fit`` of a grid starts the workers once its input is known to be one
(:func:`start_worker`, called by :mod:`isp_jax.cli.fit` and by :func:`isp_jax.calibrate`
given ``out``, through :func:`isp_jax.workflows.fit.draws_matplotlib`): one process
imports matplotlib and draws one
throwaway figure (:func:`isp_jax.report.plot_common.warm_up`: fonts and layout caches)
while the command imports JAX and fits, then forks its siblings
(``ISP_JAX_FIGURE_WORKERS``, default 2 where the platform forks, else 1), so a second
worker needs no second import. :func:`render` hands a plotting function and its
arguments (plain numpy arrays, strings, paths) to a worker and returns at once;
:func:`wait_rendered` waits for every figure and raises the first figure's error.
Without a worker (the library, or a worker that died) :func:`render` calls the function
here: the same function on the same arguments, so the same file.

A function travels by reference (pickle: its module and name), so it must be a
module-level function of a plotting module (:mod:`isp_jax.report.plot_grid`). The
worker imports that module without running
``isp_jax/__init__.py`` (it registers the packages ``isp_jax`` and ``isp_jax.report`` by
their folders only), so it never imports JAX.

A worker whose parent goes away (killed, or its pipes closed) ends quietly: every read
or write on a closed pipe ends it without a traceback.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = ["start_worker", "render", "wait_rendered", "stop_workers"]

#: the worker's program. argv: the isp_jax folder, then "jobs_fd:replies_fd" per sibling.
#: Each job is ``(function, args, kwargs)``; each reply None or the exception raised.
_WORKER_CODE = r"""
import os, pickle, queue, signal, sys, threading, types
signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C; EOF ends us


def packages(root):
    for name, folder in (("isp_jax", root), ("isp_jax.report", os.path.join(root, "report"))):
        package = types.ModuleType(name)
        package.__path__ = [folder]
        sys.modules[name] = package


def serve(source, replies):
    jobs = queue.Queue()

    def read():
        try:
            while True:
                jobs.put(pickle.load(source))
        except Exception:  # EOF (the parent closed the pipe or died) or a torn message
            jobs.put(None)

    threading.Thread(target=read, daemon=True).start()
    while (job := jobs.get()) is not None:
        function, args, kwargs = job
        try:
            function(*args, **kwargs)
            reply = None
        except Exception as exc:
            reply = exc
        try:
            data = pickle.dumps(reply)
        except Exception:
            data = pickle.dumps(RuntimeError(f"{type(reply).__name__}: {reply}"))
        replies.write(data)
        replies.flush()


def main():
    packages(sys.argv[1])
    import isp_jax.report.plot_grid  # matplotlib, once
    from isp_jax.report.plot_common import warm_up
    warm_up()  # fonts and layout caches loaded while the command fits, inherited by siblings
    channels = [(0, 1)] + [tuple(map(int, c.split(":"))) for c in sys.argv[2:]]
    mine, children = 0, []
    for k in range(1, len(channels)):
        pid = os.fork()
        if pid == 0:  # a sibling on its own pair of pipes, without an import
            mine, children = k, []
            break
        children.append(pid)
    for k, fds in enumerate(channels):  # another worker's pipe left open would hide its EOF
        if k != mine:
            for fd in fds:
                os.close(fd)
    serve(os.fdopen(channels[mine][0], "rb"), os.fdopen(channels[mine][1], "wb"))
    for pid in children:  # the parent waits for us, we for the siblings: none outlives it
        try:
            os.waitpid(pid, 0)
        except ChildProcessError:
            pass


try:
    main()
except (OSError, EOFError):  # the parent went away: nothing to report to
    pass
finally:
    os._exit(0)  # no flush of streams a dead parent may have closed
"""

#: the running workers, each with the jobs it has not answered yet (in order)
_WORKERS: list[dict] = []
#: figures handed out so far (round robin over the workers)
_HANDED = [0]

#: the first worker forks its siblings after importing matplotlib (POSIX fork, no GUI)
CAN_FORK = sys.platform.startswith("linux") and hasattr(os, "fork")


def _worker_count() -> int:
    """``ISP_JAX_FIGURE_WORKERS`` (0 keeps every figure here), default 2 where the worker
    can fork, else 1."""
    text = os.environ.get("ISP_JAX_FIGURE_WORKERS", "").strip()
    if text:
        return max(int(text), 0) if text.isdigit() else 0
    return 2 if CAN_FORK else 1


class _Forked:
    """A worker forked by the first one: the two pipes of a ``Popen``, as used here
    (it ends when its job pipe is closed)."""

    def __init__(self, jobs_fd: int, replies_fd: int):
        self.stdin = os.fdopen(jobs_fd, "wb")
        self.stdout = os.fdopen(replies_fd, "rb")

    def poll(self):
        return None  # a dead one shows as EOF on its replies (wait_rendered draws here)

    def kill(self) -> None:
        pass  # its job pipe is closed first (_stop): it reads EOF and exits

    def wait(self, timeout=None) -> None:
        pass  # the first worker waits for it (os.waitpid) before it ends


def _pipe() -> tuple[int, int]:
    """A pipe whose ends are above the standard streams' numbers: with stdout or stderr
    closed, ``os.pipe`` may return 1 or 2, which the worker's own streams would take."""
    ends = []
    for fd in os.pipe():
        if fd <= 2:
            import fcntl

            high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 3)
            os.close(fd)
            fd = high
        ends.append(fd)
    return ends[0], ends[1]


def start_worker() -> bool:
    """Start the figure workers of this process (once); False when none could start."""
    if _WORKERS:
        return True
    count = _worker_count()
    if count < 1:
        return False
    pipes = [(_pipe(), _pipe()) for _ in range(count - 1 if CAN_FORK else 0)]
    theirs = [fd for (job_r, _), (_, reply_w) in pipes for fd in (job_r, reply_w)]
    package = Path(__file__).resolve().parents[1]
    try:
        process = subprocess.Popen(
            [sys.executable, "-c", _WORKER_CODE, str(package),
             *(f"{job_r}:{reply_w}" for (job_r, _), (_, reply_w) in pipes)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, pass_fds=theirs,
            process_group=0,  # it and its forked siblings: one group, ended at once unused
        )  # fmt: skip
    except OSError:
        process = None
    for fd in theirs:
        os.close(fd)
    if process is None:
        for (_, job_w), (reply_r, _) in pipes:
            os.close(job_w), os.close(reply_r)
        return False
    _WORKERS.append({"process": process, "pending": []})
    for (_, job_w), (reply_r, _) in pipes:
        _WORKERS.append({"process": _Forked(job_w, reply_r), "pending": []})
    atexit.register(stop_workers)
    return True


#: seconds a worker is given to end after its job pipe closes, before it is killed
STOP_TIMEOUT_S = 10.0


def _stop(worker: dict) -> None:
    if worker in _WORKERS:
        _WORKERS.remove(worker)
    process = worker["process"]
    try:  # every reply was read (wait_rendered): the worker is idle, nothing is lost
        process.stdin.close()
    except OSError:
        pass
    try:  # the first worker ends once its forked siblings have (their pipes closed first)
        process.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
    process.stdout.close()


def stop_workers() -> None:
    """Stop every worker of this process and wait for them to end (run at exit; a later
    :func:`render` draws here): the forked siblings' pipes are closed first, then the
    first worker, which waits for its siblings, is waited for. Workers never handed a
    figure (a command that failed, or drew none) are killed at once, their group whole,
    instead of being waited for through their import of matplotlib. Nothing is left
    running."""
    if _WORKERS and not _HANDED[0]:
        _kill_group(_WORKERS[0]["process"])
    for worker in sorted(_WORKERS, key=lambda w: not isinstance(w["process"], _Forked)):
        _stop(worker)


def _kill_group(process) -> None:
    """Kill the first worker's process group (it and the siblings it forked): nothing they
    hold is lost, since none was handed a figure."""
    with contextlib.suppress(OSError):  # ended already
        os.killpg(process.pid, signal.SIGKILL)


def _send(process, job) -> bool:
    try:
        process.stdin.write(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))
        process.stdin.flush()
        return True
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        return False


def render(function: Callable, *args, **kwargs) -> None:
    """``function(*args, **kwargs)``, by a worker when one runs, else here.

    With a worker the call returns at once and the file exists after
    :func:`wait_rendered`.
    """
    job = (function, args, kwargs)
    alive = [w for w in _WORKERS if w["process"].poll() is None]
    if alive:
        worker = alive[_HANDED[0] % len(alive)]
        _HANDED[0] += 1
        if _send(worker["process"], job):
            worker["pending"].append(job)
            return
    function(*args, **kwargs)


def _reply(process):
    """The worker's next reply: None, an exception, or an ``EOFError`` when it has died."""
    try:
        return pickle.load(process.stdout)
    except (OSError, EOFError, pickle.UnpicklingError) as exc:  # a dead or confused worker
        return EOFError(str(exc))


def _draw_here(jobs) -> Exception | None:
    error = None
    for function, args, kwargs in jobs:
        try:
            function(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001  the first error is raised by the caller
            error = error or exc
    return error


def wait_rendered(*, raise_errors: bool = True) -> None:
    """Wait for every figure handed to the workers; raise the first figure's error.

    Figures a worker could not deliver (it died) are drawn here instead.
    """
    error = None
    for worker in list(_WORKERS):
        pending, worker["pending"] = worker["pending"], []
        for k in range(len(pending)):
            reply = _reply(worker["process"])
            if isinstance(reply, EOFError):
                _stop(worker)
                error = error or _draw_here(pending[k:])
                break
            error = error or reply
    if error is not None and raise_errors:
        raise error
