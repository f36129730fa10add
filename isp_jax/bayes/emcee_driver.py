"""emcee driver: chunked sampling with atomic ``.npz`` checkpoints and exact resume.

The chain is drawn in chunks of ``checkpoint_every`` steps; after each chunk
the whole chain so far, the acceptance counts and emcee's random state
(NumPy ``RandomState`` of the ensemble) are written to one ``.npz`` file
through a temporary file and a rename. An interrupted run loses at most the
last chunk, and ``resume=True`` continues the very same chain: because the
random state is restored, interrupted + resumed is bit-for-bit the
uninterrupted chain of the same seed (tested). emcee's ``HDFBackend`` would
write every step (much slower, and it needs h5py, not a dependency).

Moves: differential evolution (ter Braak 2006; emcee's ``DEMove``, step
``γ (x_j - x_k)`` with ``γ = 2.38 / sqrt(2 ndim)``), with 10% of the steps at
``γ = 1`` (ter Braak's mode-jumping steps). Measured on the correlated
linear-Gaussian posterior of the tests: τ ≈ 11 steps against ≈ 35 for the
default stretch move (3x fewer steps for the same effective samples), both
unbiased. emcee 3.1.6's ``DESnookerMove`` is **not** used: alone it gave
posterior widths 0.66 of the analytic ones (acceptance 0.94) and, mixed in at
20% (emcee's documented recipe), widths 0.96 (4 σ off with 3,000 effective
samples): its direction ``u = delta / sqrt(|delta|)`` is not a unit vector,
so the proposal is not reversible with the Metropolis factor it applies.
``moves="stretch"`` selects emcee's default.

The DE moves run as :class:`isp_jax.bayes.moves.FusedDEMove`: both halves of a step in
one compiled call instead of emcee's two calls and Python loop, emcee's own ``DEMove``
chain bit for bit (tested).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import emcee
import numpy as np

from isp_jax.bayes.logpost import LogPosterior
from isp_jax.bayes.moves import MOVES, get_move
from isp_jax.errors import InputError
from isp_jax.outputs import atomic_file

__all__ = ["ChainRun", "run_emcee", "make_moves", "MOVES", "load_checkpoint"]


def make_moves(name: str, log_prob=None):
    """emcee moves by name (:data:`isp_jax.bayes.moves.MOVES`): ``"de"`` (default, see the
    module docstring) or ``"stretch"``.

    With a JAX ``log_prob`` (scalar, jittable), ``"de"`` is the same mixture of
    :class:`~isp_jax.bayes.moves.FusedDEMove`: the same chain, one call per step.
    """
    return get_move(name).build(log_prob)


@dataclass(frozen=True)
class ChainRun:
    """A drawn chain: ``chain (n_steps, n_walkers, ndim)``, ``log_prob (n_steps, n_walkers)``."""

    chain: np.ndarray
    log_prob: np.ndarray
    accepted: np.ndarray  # (n_walkers,) accepted proposals over all steps
    wall_s: float
    resumed_from: int  # steps already in the checkpoint when this run began

    @property
    def n_steps(self) -> int:
        return self.chain.shape[0]

    @property
    def acceptance(self) -> float:
        return float(np.mean(self.accepted) / max(self.n_steps, 1))


def _save(path: Path, chain, log_prob, accepted, rng_state, meta: dict) -> None:
    """Write the checkpoint atomically (:func:`isp_jax.outputs.atomic_file`)."""
    with atomic_file(path, "wb") as f:
        np.savez(
            f,
            chain=chain,
            log_prob=log_prob,
            accepted=accepted,
            rng_keys=rng_state[1],
            rng_pos=np.int64(rng_state[2]),
            rng_has_gauss=np.int64(rng_state[3]),
            rng_cached=np.float64(rng_state[4]),
            meta=np.array(json.dumps(meta)),
        )


_CHECKPOINT_ARRAYS = ("chain", "log_prob", "accepted", "rng_keys", "rng_pos",
                      "rng_has_gauss", "rng_cached", "meta")  # fmt: skip


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The arrays of a checkpoint, its ``meta`` dict and the random state tuple;
    InputError for a file that is not a whole checkpoint (truncated, corrupt, foreign)."""
    try:
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as z:  # closed if corrupt
            out = {k: z[k] for k in z.files}
        missing = [k for k in _CHECKPOINT_ARRAYS if k not in out]
        if missing:
            raise ValueError(f"no {missing[0]!r} array")
        out["meta"] = json.loads(str(out["meta"]))
        if not isinstance(out["meta"], dict):
            raise ValueError("its 'meta' is not a JSON object")
        out["rng_state"] = (
            "MT19937",
            out.pop("rng_keys"),
            int(out.pop("rng_pos")),
            int(out.pop("rng_has_gauss")),
            float(out.pop("rng_cached")),
        )
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(
            f"cannot read the chain checkpoint ({exc}); delete it or run without resume=True "
            "(the command line's --resume)",
            path=path,
        ) from None
    return out


def _resume_from(path: Path, meta: dict) -> dict:
    if not path.is_file():
        raise InputError("resume: no chain checkpoint to continue; run without resume=True "
                         "(the command line's --resume)", path=path)  # fmt: skip
    saved = load_checkpoint(path)
    for key in ("names", "n_walkers", "moves", "seed", "fingerprint"):
        if saved["meta"].get(key) != meta.get(key):
            raise InputError(
                f"resume: the checkpoint was drawn with another {key} "
                f"({saved['meta'].get(key)!r}, now {meta.get(key)!r}); run without resume=True "
                "(the command line's --resume)",
                path=path,
            )
    return saved


def _report(done: int, total: int, t0: float, accepted: np.ndarray) -> None:
    rate = float(np.mean(accepted)) / max(done, 1)
    print(
        f"emcee: {done}/{total} steps ({100 * done / total:.0f}%), "
        f"{time.perf_counter() - t0:.1f} s, acceptance {rate:.2f}",
        file=sys.stderr,
        flush=True,
    )


def _chunks(done: int, total: int, every: int):
    while done < total:
        n = min(every, total - done)
        yield n
        done += n


def run_emcee(
    logpost: LogPosterior,
    walkers0: np.ndarray,
    *,
    steps: int,
    seed: int,
    moves: str = "de",
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 500,
    resume: bool = False,
    progress: bool = True,
    fingerprint: str = "",
) -> ChainRun:
    """Draw ``steps`` ensemble steps (in total, counting any resumed ones) from ``walkers0``."""
    n_walkers, ndim = walkers0.shape
    meta = {
        "names": list(logpost.names),
        "n_walkers": n_walkers,
        "moves": moves,
        "seed": seed,
        "fingerprint": fingerprint,
    }
    path = None if checkpoint is None else Path(checkpoint)
    chains, log_probs = [np.empty((0, n_walkers, ndim))], [np.empty((0, n_walkers))]
    accepted = np.zeros(n_walkers)
    rng_state = np.random.RandomState(seed).get_state()
    state = emcee.State(walkers0, log_prob=logpost.batch(walkers0), random_state=rng_state)
    if resume:
        if path is None:
            raise InputError("resume: needs a checkpoint path")
        saved = _resume_from(path, meta)
        chains, log_probs = [saved["chain"]], [saved["log_prob"]]
        accepted = saved["accepted"].astype(np.float64)
        state = emcee.State(
            saved["chain"][-1], log_prob=saved["log_prob"][-1], random_state=saved["rng_state"]
        )
    resumed_from = done = chains[0].shape[0]
    sampler = emcee.EnsembleSampler(
        n_walkers, ndim, logpost.batch, vectorize=True, moves=make_moves(moves, logpost.log_prob)
    )
    t0 = time.perf_counter()
    bar = progress and _has_tqdm() and sys.stderr.isatty()
    for n in _chunks(done, steps, max(1, int(checkpoint_every))):
        with _sigint_to_flag() as stop, warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # emcee's -inf log-prob proposals
            for new in sampler.sample(state, iterations=n, progress=bar):
                state = new
                if stop.is_set():
                    break
        chains.append(sampler.get_chain())
        log_probs.append(sampler.get_log_prob())
        accepted = accepted + sampler.backend.accepted
        done += sampler.iteration
        sampler.reset()
        if path is not None:
            _save(
                path,
                np.concatenate(chains),
                np.concatenate(log_probs),
                accepted,
                state.random_state,
                {**meta, "n_steps": done},
            )
        if progress and not bar:
            _report(done, steps, t0, accepted)
        if stop.is_set():
            where = f"; the chain so far is in {path}" if path is not None else ""
            raise KeyboardInterrupt(f"stopped after {done} of {steps} steps{where}")
    return ChainRun(
        np.concatenate(chains),
        np.concatenate(log_probs),
        accepted,
        time.perf_counter() - t0,
        resumed_from,
    )


@contextlib.contextmanager
def _sigint_to_flag():
    """Ctrl-C sets a flag checked between steps (so the chain so far is saved and emcee
    prints no traceback); a second Ctrl-C interrupts at once. Main thread only."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def _has_tqdm() -> bool:
    """emcee's own bar needs tqdm; without it we print one line per checkpoint instead."""
    try:
        import tqdm  # noqa: F401
    except ImportError:
        return False
    return True
