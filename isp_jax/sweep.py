"""Chunked, vmapped and sharded evaluation of a function over grids of poses or parameters.

:func:`sweep_points` maps a per-point function over the leading axis of a
pytree of arrays; :func:`sweep_grid` over the Cartesian product of 1-D axes
(the product is never materialised). Both:

- compile **once**, for one fixed chunk size, and loop over chunks in Python; the
  last chunk is padded with copies of the last point (row), so memory is bounded by
  the chunk, not by the grid;
- :func:`sweep_grid` evaluates blocks of whole rows of its first axis with one
  ``jax.vmap`` per axis, so what depends on one axis only (the sine of Ω, a joint's
  quaternion) is computed once per value of that axis, not once per point
  (``experiments/bench.py`` times the η surface against numpy's broadcast); when one
  row exceeds the chunk, chunks of flat indices whose points are
  gathered from the axes inside the program;
- shard each chunk over a 1-D mesh of all devices (``NamedSharding(mesh,
  P("d"))``), the chunk size rounded up to a multiple of the device count;
- build each chunk with ``jax.make_array_from_callback``, so every process only
  materialises the rows of its own devices; for :func:`sweep_grid` a chunk is only its
  row (or flat) indices, and the points are gathered from the (small, replicated) axes
  inside the compiled program. Under ``jax.distributed`` the same
  code runs unchanged: ``jax.devices()`` is then the global device list, every
  process computes the same chunk boundaries from the same axes, feeds its local
  shards, and the result is gathered with ``process_allgather`` (tested with two
  CPU processes; CPU collectives need ``jax_cpu_collectives_implementation="gloo"``);
- keep one chunk in flight while the previous one is copied back (JAX's
  asynchronous dispatch overlaps the two);
- hold glibc's heap thresholds steady (:func:`~isp_jax.runtime.heap.steady_heap`): the
  chunks' buffers are then reused, not mapped afresh, whatever the process did before;
- compile with :func:`~isp_jax.runtime.vector_atan.vector_atan_jit`: on the CPU the
  float64 ``atan`` of η (eq. 34) runs as a vectorised loop (the same values to 1 ulp),
  with :data:`~isp_jax.runtime.compile_options.GRID_CPU_OPTIONS`.

:data:`QUANTITIES` are the surfaces over the turntable pose ``(Ω, α)`` that
``isp-jax sweep`` and the experiments draw.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from isp_jax._float64 import float64
from isp_jax._progress import progress
from isp_jax.algebra.quaternion import from_axis_angle
from isp_jax.errors import InputError
from isp_jax.models import chain
from isp_jax.models.eta import eta
from isp_jax.models.setups import load_setup
from isp_jax.rotation import paper_decomposition, twist_angle
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import GRID_CPU_OPTIONS
from isp_jax.runtime.heap import steady_heap
from isp_jax.runtime.vector_atan import vector_atan_jit
from isp_jax.units import ARCSEC_PER_RAD

__all__ = [
    "DEFAULT_CHUNK",
    "ETA_CHUNK",
    "LARGE_CHUNK",
    "Quantity",
    "QUANTITIES",
    "device_mesh",
    "sweep_grid",
    "sweep_points",
    "pose_surface",
]

DEFAULT_CHUNK = 65_536
#: the chunk of the pose surfaces whose per-point work is light (the exact readouts):
#: 1,048,576 points, 8 MiB per float64 buffer. Below the C allocator's largest mmap
#: threshold (32 MiB), so one chunk's buffers are reused by the next instead of mapped
#: afresh (at 4,194,304 points the page faults of fresh buffers cost more than the work)
LARGE_CHUNK = 1_048_576
#: the chunk of η: :data:`LARGE_CHUNK` points, as the readouts. Its program keeps two 8 MiB
#: intermediate buffers beside its output, which the steady heap (:func:`steady_heap`)
#: reuses from chunk to chunk (576 page faults per 4096 x 4096 surface, the result's own, as
#: at 262,144 points; at 2,097,152 the faults come back, 8,000-40,000), and a quarter of the
#: chunks is a quarter of the host's waits for them (context switches per 4096 x 4096 surface:
#: 240 at 262,144 points, 65 here), time in which the process runs nothing
ETA_CHUNK = LARGE_CHUNK
DEG_PER_RAD = 180.0 / math.pi


def device_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh ``("d",)`` over ``devices`` (default all; global under jax.distributed)."""
    return Mesh(np.array(devices if devices is not None else jax.devices()), ("d",))


def _chunk_size(requested: int, n_devices: int) -> int:
    if not isinstance(requested, int | np.integer) or requested < 1:
        raise InputError(f"chunk_size must be a positive integer, got {requested!r}")
    return int(math.ceil(requested / n_devices) * n_devices)


def _to_host(x: jax.Array) -> np.ndarray:
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


@bounded_cache(64)
def _compiled(fn: Callable, sharding: NamedSharding):
    # Keyed on the function object: the same fn (and chunk shape) reuses its compile.
    return vector_atan_jit(jax.vmap(fn), cpu_compiler_options=GRID_CPU_OPTIONS,
                           in_shardings=sharding, out_shardings=sharding)  # fmt: skip


@bounded_cache(64)
def _star(fn: Callable) -> Callable:
    """``p -> fn(*p)``, one wrapper per ``fn`` so :func:`_compiled` can cache it."""
    return lambda p: fn(*p)


@bounded_cache(64)
def _compiled_grid(fn: Callable, shape: tuple[int, ...], sharding: NamedSharding):
    """``(flat indices, *axes) -> vmap(fn)`` at the grid points: the points are gathered
    from the (replicated) axes inside the program, not built and sent by the host."""
    replicated = NamedSharding(sharding.mesh, P())

    def program(flat, *axes):
        index = jnp.unravel_index(flat, shape)
        return jax.vmap(fn)(tuple(a[i] for a, i in zip(axes, index, strict=True)))

    return vector_atan_jit(program, cpu_compiler_options=GRID_CPU_OPTIONS,
                           in_shardings=(sharding, *[replicated] * len(shape)),
                           out_shardings=sharding)  # fmt: skip


@bounded_cache(64)
def _compiled_rows(fn: Callable, n_axes: int, sharding: NamedSharding):
    """``(row indices, *axes) -> fn`` over the rows' block of the grid, by one ``jax.vmap``
    per axis: what depends on one axis only (a turntable angle's sine, a joint's
    quaternion) can be computed once per value of that axis, not once per grid point
    (where ``fn`` materialises it, :func:`isp_jax.runtime.fusion.materialised`: XLA's
    loop fusion otherwise evaluates it again at every point)."""
    replicated = NamedSharding(sharding.mesh, P())
    per_block = fn
    for k in reversed(range(n_axes)):
        per_block = jax.vmap(per_block, in_axes=tuple(0 if j == k else None for j in range(n_axes)))

    def program(rows, first, *rest):
        return per_block(first[rows], *rest)

    return vector_atan_jit(program, cpu_compiler_options=GRID_CPU_OPTIONS,
                           in_shardings=(sharding, *[replicated] * n_axes),
                           out_shardings=sharding)  # fmt: skip


def _run_rows(fn, axes, *, chunk_size: int, mesh: Mesh | None):
    """The grid of ``axes`` in blocks of whole rows of the first axis (each block at most
    ``chunk_size`` points, rounded to the device count); the last block padded with the
    last row."""
    mesh = mesh if mesh is not None else device_mesh()
    sharding = NamedSharding(mesh, P("d"))
    n_rows, row_size = axes[0].size, math.prod(a.size for a in axes[1:])
    rows = min(_chunk_size(max(chunk_size // row_size, 1), mesh.size),
               _chunk_size(n_rows, mesh.size))  # fmt: skip
    program = _compiled_rows(fn, len(axes), sharding)
    replicated = NamedSharding(mesh, P())
    on_device = [jax.device_put(a, replicated) for a in axes]

    def dispatch(start: int):
        index = np.minimum(np.arange(start, start + rows), n_rows - 1)
        block = jax.make_array_from_callback(index.shape, sharding, lambda idx: index[idx])
        return program(block, *on_device)

    return _pipelined(dispatch, n_rows, rows)


def _pipelined(dispatch, n: int, step: int):
    """``dispatch(start)`` for ``start = 0, step, ...`` into one host result of ``n`` rows;
    each chunk is dispatched before the previous one is copied back (JAX's asynchronous
    dispatch overlaps the two). The C heap is held steady first (:func:`steady_heap`), so
    each chunk's buffers reuse the previous chunk's memory in every process."""
    steady_heap()
    result, pending = None, None
    starts = range(0, n, step)
    if len(starts) > 1:
        starts = progress(starts, desc="sweep", unit="chunk")
    for start in starts:
        current = (start, dispatch(start))
        if pending is not None:
            result = _store(result, *pending, n)
        pending = current
    return _store(result, *pending, n)


def _run(fn, n_points: int, rows, *, chunk_size: int, mesh: Mesh | None, axes=None):
    """Evaluate ``vmap(fn)`` chunk by chunk; ``rows(flat_indices)`` gives a chunk's inputs,
    or, for a grid, ``axes`` (the 1-D axes whose Cartesian product is the grid)."""
    mesh = mesh if mesh is not None else device_mesh()
    sharding = NamedSharding(mesh, P("d"))
    # small grids run as one chunk of their own size (rounded to the device count)
    chunk = min(_chunk_size(chunk_size, mesh.size), _chunk_size(n_points, mesh.size))
    if axes is not None:
        grid = _compiled_grid(fn, tuple(a.size for a in axes), sharding)
        replicated = NamedSharding(mesh, P())
        on_device = [jax.device_put(a, replicated) for a in axes]

    def sharded(leaf):
        return jax.make_array_from_callback(leaf.shape, sharding, lambda idx: leaf[idx])

    def dispatch(start: int):
        flat = np.minimum(np.arange(start, start + chunk), n_points - 1)  # pad with the last
        if axes is not None:
            return grid(sharded(flat), *on_device)
        leaves, tree = jax.tree.flatten(rows(flat))
        return _compiled(fn, sharding)(jax.tree.unflatten(tree, [sharded(x) for x in leaves]))

    return _pipelined(dispatch, n_points, chunk)


def _store(result, start: int, out, n_points: int):
    """Copy a chunk's valid rows into the preallocated host result (allocated on first use)."""
    host = jax.tree.map(_to_host, out)
    if result is None:
        result = jax.tree.map(lambda x: np.empty((n_points, *x.shape[1:]), x.dtype), host)
    stop = min(n_points, start + jax.tree.leaves(host)[0].shape[0])

    def put(dst, src):
        dst[start:stop] = src[: stop - start]
        return dst

    return jax.tree.map(put, result, host)


@float64
def sweep_points(
    fn: Callable, points, *, chunk_size: int = DEFAULT_CHUNK, mesh: Mesh | None = None
):
    """``fn`` over the leading axis of the pytree ``points``, as numpy arrays ``(n, ...)``.

    ``fn`` takes one point (the pytree with the leading axis removed) and
    returns a pytree of arrays. One compiled program serves every chunk.
    """
    leaves = [np.asarray(x) for x in jax.tree.leaves(points)]
    if not leaves or any(x.ndim == 0 for x in leaves):
        raise InputError("points: need arrays with a leading point axis")
    n = leaves[0].shape[0]
    if n == 0 or any(x.shape[0] != n for x in leaves):
        raise InputError(
            f"points: leading axes must agree and be > 0, got {[x.shape for x in leaves]}"
        )
    host = jax.tree.map(np.asarray, points)
    return _run(
        fn, n, lambda flat: jax.tree.map(lambda x: x[flat], host), chunk_size=chunk_size, mesh=mesh
    )


@float64
def sweep_grid(
    fn: Callable, axes: Sequence, *, chunk_size: int = DEFAULT_CHUNK, mesh: Mesh | None = None
):
    """``fn(*values)`` over the Cartesian product of the 1-D ``axes`` (``ij`` order).

    Returns numpy arrays of shape ``(len(axes[0]), len(axes[1]), ..., *out_shape)``.
    """
    axes = [np.asarray(a, dtype=np.float64) for a in axes]
    if not axes or any(a.ndim != 1 or a.size == 0 for a in axes):
        raise InputError("axes: need one or more non-empty 1-D arrays")
    shape = tuple(a.size for a in axes)
    _chunk_size(chunk_size, 1)  # checked before any work
    if math.prod(shape[1:]) <= chunk_size:  # blocks of whole rows: one vmap per axis
        return _run_rows(fn, axes, chunk_size=chunk_size, mesh=mesh)
    out = _run(_star(fn), math.prod(shape), None, chunk_size=chunk_size, mesh=mesh, axes=axes)
    return jax.tree.map(lambda x: x.reshape(*shape, *x.shape[1:]), out)


# ------------------------------------------------- surfaces over the turntable pose


@dataclasses.dataclass(frozen=True)
class Quantity:
    """A surface over the pose ``(Ω, α)``: ``fn(setup, omega_rad, alpha_rad)`` in ``unit``."""

    name: str
    unit: str
    description: str
    fn: Callable
    #: the default points per chunk (:func:`pose_surface`): large where the work is light
    chunk: int = DEFAULT_CHUNK


def _commands(setup: chain.Setup, omega, alpha) -> dict:
    """The setup's commands at envelope values (Ω, α), the others at their defaults (paper:
    the platform counter-rotated to (-Ω, -α)); see :meth:`Setup.pose_commands`."""
    return setup.pose_commands(omega, alpha)


def _readout(setup, omega, alpha, channel: int):
    return chain.readout(setup, {}, _commands(setup, omega, alpha))[channel]


def _twist_gap(setup, omega, alpha):
    """Exact twist minus eq. 33's spin of the platform's -Ω turn about its axis tilted by α."""
    axis = jnp.stack([0.0 * alpha, -jnp.sin(alpha), jnp.cos(alpha)], axis=-1)  # Rx(α) z
    q = from_axis_angle(axis, -omega)
    z = jnp.array([0.0, 0.0, 1.0])
    return twist_angle(q, z) - paper_decomposition(q, z)[1]


QUANTITIES: dict[str, Quantity] = {
    q.name: q
    for q in (
        Quantity(
            "eta", "deg", "η of eq. 34", lambda s, o, a: DEG_PER_RAD * eta(o, a), ETA_CHUNK
        ),
        Quantity(
            "readout_az", "deg", "exact azimuth readout, ideal chain",
            lambda s, o, a: DEG_PER_RAD * _readout(s, o, a, 0), LARGE_CHUNK,
        ),
        Quantity(
            "readout_el", "deg", "exact elevation readout, ideal chain",
            lambda s, o, a: DEG_PER_RAD * _readout(s, o, a, 1), LARGE_CHUNK,
        ),
        Quantity(
            "gap_az", "arcsec", "exact azimuth readout minus the eq. 34 prediction -η",
            lambda s, o, a: ARCSEC_PER_RAD * (_readout(s, o, a, 0) + eta(o, a)), LARGE_CHUNK,
        ),
        Quantity(
            "gap_el", "arcsec", "exact elevation readout (eq. 34 predicts 0): the coupling",
            lambda s, o, a: ARCSEC_PER_RAD * _readout(s, o, a, 1), LARGE_CHUNK,
        ),
        Quantity(  # per point a rotation, its twist and decomposition: 234 MB at LARGE_CHUNK
            "twist_gap", "arcsec", "exact twist minus eq. 33's spin of the platform turn",
            lambda s, o, a: ARCSEC_PER_RAD * _twist_gap(s, o, a),
        ),
    )
}  # fmt: skip


def pose_surface(
    quantity: str,
    omega_deg: Sequence[float],
    alpha_deg: Sequence[float],
    *,
    setup: chain.Setup | str = "paper",
    chunk_size: int | None = None,
    mesh: Mesh | None = None,
) -> np.ndarray:
    """``QUANTITIES[quantity]`` over the grid, shape ``(len(alpha_deg), len(omega_deg))``.

    Rows are elevations α, columns azimuths Ω (so ``imshow`` puts Ω on x).
    ``chunk_size``: points per compiled chunk (default the quantity's ``chunk``).
    """
    if quantity not in QUANTITIES:
        raise InputError(f"quantity: unknown {quantity!r}; expected one of {sorted(QUANTITIES)}")
    setup = load_setup(setup)
    alpha = np.deg2rad(np.asarray(alpha_deg, dtype=np.float64))
    omega = np.deg2rad(np.asarray(omega_deg, dtype=np.float64))
    fn = _pose_fn(quantity, setup)
    chunk = QUANTITIES[quantity].chunk if chunk_size is None else chunk_size
    return sweep_grid(fn, [alpha, omega], chunk_size=chunk, mesh=mesh)


@bounded_cache(64)
def _pose_fn(quantity: str, setup: chain.Setup) -> Callable:
    """``(α, Ω) -> value``, one function object per (quantity, setup) so compiles are reused."""
    q = QUANTITIES[quantity]
    return lambda alpha, omega: q.fn(setup, omega, alpha)
