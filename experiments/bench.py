"""isp_jax against the numpy/scipy programs a user would write, in one process.

Rows (``--json FILE`` writes ``{"machine", "date", "results": {name: {"isp_jax_s",
"peer_s", "speedup", "agree", ...}}}``; ``speedup = peer_s / isp_jax_s``; ``agree`` is
the largest disagreement between the two answers, in the unit the row states):

- ``single_fit_warm`` / ``single_fit_cold``: :func:`isp_jax.fit` of the kinematic
  model on the embedded example (63 poses, both channels, 8 free terms), warm and first
  call (compilation included), against ``scipy.optimize.least_squares`` ``lm`` (``trf``
  in the details) on the same model in numpy. agree: max |Δθ| / stderr.
- ``batched_fit_1000`` / ``batched_fit_10000``: :func:`isp_jax.fit_batch` of N
  simulated grids in one call (chunks of 1,000; the faster of two warm calls) with its
  default solver ``chord`` (verified chord Gauss-Newton, optimistix LM for the grids it
  cannot verify; the details add ``gauss_newton_fixed`` and, full mode, ``lm``), against the
  scipy ``lm`` loop: the median time per fit over ``peer_fits`` grids, times N (the
  machine is shared; medians and minima keep other people's load out of both sides).
  Both modes fit the N grids the name says (``--quick`` times fewer scipy fits).
  agree: max |Δθ| / stderr.
- ``emcee_step``: seconds per ensemble step of emcee (32 walkers, the same moves, seed
  and start) as :func:`isp_jax.bayes.sample` runs it (the JAX posterior, both halves of
  each DE step in one call: :class:`isp_jax.bayes.moves.FusedDEMove`) against emcee's
  ``DEMove`` with a per-walker numpy posterior (the details add emcee's two-call
  ``DEMove`` on the JAX posterior, ``vectorize=True``, and a numpy posterior broadcast
  over walkers); both sides the median of three runs of the same chain. agree: max
  |Δ log p| at the start; the details give the largest difference between the two
  chains (the same chain, bit for bit).
- ``nuts_ess``: seconds per effective sample (the smallest n_eff over the terms, whole
  call including compilation) of :func:`isp_jax.bayes.sample` with NUTS against emcee
  with the JAX posterior. agree: max |Δ mean| / posterior sd.
- ``eta_surface``: :func:`isp_jax.sweep.pose_surface` of η (eq. 34) on 4096 x 4096
  poses against numpy broadcasting (the details add the same η as one jitted broadcast,
  ``direct_jit_s``, to tell the sweep's cost from XLA's arithmetic) and the 1024 x 1024
  exact-readout surface against the numpy rotation-matrix chain, each side in a fresh
  process of its own (a 128 MB surface's page faults depend on the heap the rows before it
  left). ``eta_surface_2dev``: the same on 2 CPU devices (with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=2``).
  agree: max |Δη| in arcsec.
- ``readout_surface``: the exact-readout surface (``pose_surface("readout_az")``, 1024 x 1024
  poses in both modes) against the numpy rotation-matrix chain. agree: arcsec.
- ``pointing_fit_repeat``: a repeated in-process :func:`isp_jax.calibrate` of the 54-star
  AuxTel run of 2022-04-06 (the eight standard terms, the verdict, and the exact
  leave-one-star-out RMS of the same terms; the median of ``repeats`` calls after one
  warm-up) against katpoint's ``PointingModel.fit`` of its standard terms P1, P3-P8 on
  the same stars (``experiments/katpoint_fit_script.py``). agree: |Δ sky RMS| arcsec of
  the same seven terms (katpoint's P1, P3-P8 span IA, IE, NPAE, CA, AN, AW, TF).
- ``pointing_cli_warm``: the whole process ``isp-jax fit RUN.dat --out D`` (report and
  figures, a filled compile cache) against the whole process of the katpoint script
  (reads the run, fits, writes the model), each the median of ``cli_runs`` processes
  taking turns; the details add each process's CPU seconds, its waited-for children
  included (``cpu_s``, ``peer_cpu_s``, ``cpu_ratio``: what a loaded machine
  distorts least). agree: |Δ sky RMS| arcsec. Both pointing rows need katpoint (``pip install
  .[peers]``) and are skipped with a message without it.
- ``pointing_terms_auto``: the whole process ``isp-jax fit RUN.dat --terms auto --out D``
  (the sky model's choice and its nested leave-one-out and leave-block-out scores, report
  and figures, a filled compile cache) against the plain ``isp-jax fit RUN.dat`` process
  (the peer: how many plain fits one ``--terms auto`` costs), each the median of
  ``cli_runs // 2`` (at least 1) processes. agree: |Δ nested LOO| arcsec against the
  ``auto`` figure of ``experiments/results/sky_model_table.json`` for the run (same result).
- ``cli_cold`` / ``cli_warm``: whole ``isp-jax fit`` processes on the example (fit, report,
  figures), each the median of ``cli_runs`` processes, with an empty persistent
  compilation cache (``ISP_JAX_CACHE_DIR``, a fresh one each) and with a filled one,
  taking turns with ``cli_runs`` processes of the plain scipy script
  ``experiments/scipy_fit_script.py`` (reads the CSV, ``least_squares`` on the same 8
  terms, writes JSON and one matplotlib figure); the details give the breakdown
  (imports, tracing, compilation, build + fit, figures and report) and every run.
  agree: max |Δθ| / stderr between the two fit.json files.

Usage: ``python experiments/bench.py [--quick] [--json FILE] [--only ROW,...]``; on the
2-core machine ``--quick`` takes about 1.5 minutes and the full run about 3 minutes.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_numpy_peers as peers  # noqa: E402

ROWS = (
    "single_fit_warm",
    "single_fit_cold",
    "batched_fit_1000",
    "batched_fit_10000",
    "emcee_step",
    "nuts_ess",
    "eta_surface",
    "eta_surface_2dev",
    "readout_surface",
    "cli_warm",
    "cli_cold",
    "design_21",
    "pointing_fit_repeat",
    "pointing_cli_warm",
    "pointing_terms_auto",
)
# batch: row name -> number of fits; lm: also time the LM batch (N <= 1000)
FULL = {"batch": {"1000": 1000, "10000": 10000}, "peer_fits": 200, "lm": True,
        "emcee_steps": 1000, "sampler_steps": 1000, "eta_n": 4096, "readout_n": 1024,
        "repeats": 20, "cli_runs": 5}  # fmt: skip
QUICK = {"batch": {"1000": 1000, "10000": 10000}, "peer_fits": 20, "lm": False,
         "emcee_steps": 150, "sampler_steps": 200, "eta_n": 1024, "readout_n": 1024,
         "repeats": 5, "cli_runs": 3}  # fmt: skip
TRUTH_SD_ARCSEC = 300.0
NOISE_ARCSEC = 5.0


def timed(fn, *args, **kwargs):
    """``(result, seconds)`` of one call."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def best_of(fn, repeats: int) -> float:
    """The median wall time of ``repeats`` calls (the machine is shared: medians, not means)."""
    return float(np.median([timed(fn)[1] for _ in range(repeats)]))


def row(isp_s: float, peer_s: float, agree: float, **details) -> dict:
    return {
        "isp_jax_s": float(isp_s),
        "peer_s": float(peer_s),
        "speedup": float(peer_s / isp_s),
        "agree": float(agree),
        **details,
    }


# ------------------------------------------------------------------ shared data


def example_problem():
    """The embedded example grid and its default kinematic problem (``build_problem``)."""
    from isp_jax.build import build_problem
    from isp_jax.data import example_grid_path, read_grid

    grid = read_grid(example_grid_path())
    problem, build_s = timed(build_problem, grid)
    return grid, problem, build_s


def numpy_data(data) -> dict:
    """``problem.data`` as the numpy dict the peer reads (one grid or a stack)."""
    return {
        "commands": {k: np.asarray(v) for k, v in data["commands"].items()},
        "readout_az": np.asarray(data["readout_az"]),
        "readout_el": np.asarray(data["readout_el"]),
        "sigma": np.asarray(data["sigma"]),
        "mask": np.asarray(data["mask"]),
    }


def simulated_stack(problem, n: int, seed: int = 6):
    """``n`` grids of the problem's poses: truths ~ N(0, 300") on the free terms, 5" noise."""
    from isp_jax.models import chain

    rng = np.random.default_rng(seed)
    truth = rng.normal(0.0, TRUTH_SD_ARCSEC, (n, problem.n_params))
    errors = {name: truth[:, i : i + 1] * peers.ARCSEC for i, name in enumerate(problem.names)}
    commands = {k: np.asarray(v)[None, :] for k, v in problem.data["commands"].items()}
    az, el = (np.asarray(x) for x in chain.readout("paper", errors, commands))
    noise = rng.normal(0.0, NOISE_ARCSEC * peers.ARCSEC, (2, *az.shape))
    stack = dict(problem.data) | {"readout_az": az + noise[0], "readout_el": el + noise[1]}
    return stack, truth


# ------------------------------------------------------------------ rows


def bench_single_fit(problem, repeats: int, build_s: float) -> dict:
    from isp_jax import fit

    result, cold_s = timed(fit, problem)
    warm_s = best_of(lambda: fit(problem), repeats)
    data, names = numpy_data(problem.data), problem.names
    lm, lm_first_s = timed(peers.fit_scipy, names, data, "lm")
    trf = peers.fit_scipy(names, data, "trf")
    lm_s = best_of(lambda: peers.stderr_scipy(peers.fit_scipy(names, data, "lm")), repeats)
    trf_s = best_of(lambda: peers.stderr_scipy(peers.fit_scipy(names, data, "trf")), repeats)
    agree_lm = np.max(np.abs(lm.x - result.value) / result.stderr)
    agree_trf = np.max(np.abs(trf.x - result.value) / result.stderr)
    se_ratio = np.max(np.abs(peers.stderr_scipy(lm) / result.stderr - 1.0))
    common = {"agree_unit": "max |dtheta|/stderr", "converged": bool(result.converged),
              "iterations": int(result.iterations), "scipy_lm_nfev": int(lm.nfev),
              "stderr_rel_diff_vs_scipy": float(se_ratio)}  # fmt: skip
    warm = row(warm_s, lm_s, agree_lm, scipy_trf_s=trf_s, agree_trf=float(agree_trf), **common)
    cold = row(cold_s, lm_first_s, agree_lm, build_problem_s=build_s, **common)
    return {"single_fit_warm": warm, "single_fit_cold": cold}


def scipy_loop(names, data_stack, n: int) -> tuple[np.ndarray, float]:
    """Fit the first ``n`` grids one by one with scipy ``lm``: values, median seconds per fit.

    The median of the per-fit times, not the total: the machine is shared, and a burst of
    someone else's load should not be charged to the peer (nor, below, to isp_jax).
    """
    base = numpy_data(data_stack)
    values, seconds = [], []
    for i in range(n):
        one = base | {"readout_az": base["readout_az"][i], "readout_el": base["readout_el"][i]}
        fitted, s = timed(peers.fit_scipy, names, one, "lm")
        values.append(fitted.x)
        seconds.append(s)
    return np.array(values), float(np.median(seconds))


def _batch_solver(problem, stack, solver: str, peer_values, chunk: int) -> dict:
    from isp_jax import fit_batch

    _, cold_s = timed(fit_batch, problem, stack, solver=solver, chunk_size=chunk)
    res, warm_s = timed(fit_batch, problem, stack, solver=solver, chunk_size=chunk)
    warm_s = min(warm_s, timed(fit_batch, problem, stack, solver=solver, chunk_size=chunk)[1])
    m = min(len(res), len(peer_values))
    agree = np.max(np.abs(res.value[:m] - peer_values[:m]) / res.stderr[:m])
    return {"warm_s": warm_s, "first_call_s": cold_s, "agree": float(agree),
            "converged_fraction": float(np.mean(res.converged)),
            "refitted_fraction": float(np.mean(res.refitted)),
            "iterations_median": float(np.median(res.iterations)),
            "iterations_max": int(np.max(res.iterations))}  # fmt: skip


def bench_batched(problem, sizes: dict, peer_fits: int, with_lm: bool) -> dict:
    """Rows ``batched_fit_<name>`` for ``sizes = {name: n_fits}`` (quick mode: smaller n)."""
    stack, _ = simulated_stack(problem, max(sizes.values()))
    peer_values, per_fit_peer = scipy_loop(problem.names, stack, peer_fits)
    chunk = min(1000, *sizes.values())  # one compiled chunk size for every row
    out = {}
    for name, n in sizes.items():
        sub = stack | {k: stack[k][:n] for k in ("readout_az", "readout_el")}
        default = _batch_solver(problem, sub, "chord", peer_values, chunk)
        gn = _batch_solver(problem, sub, "gauss_newton_fixed", peer_values, chunk)
        lm = None
        if with_lm and n <= 1000:
            lm = _batch_solver(problem, sub, "lm", peer_values, chunk)
        out[f"batched_fit_{name}"] = row(
            default["warm_s"], per_fit_peer * n, default["agree"],
            agree_unit="max |dtheta|/stderr", solver="chord (fit_batch's default)", n_fits=n,
            isp_jax_per_fit_s=default["warm_s"] / n, peer_per_fit_s=per_fit_peer,
            peer_timed_fits=peer_fits, chunk_size=chunk, chord=default,
            gauss_newton_fixed=gn, gauss_newton_fixed_speedup=per_fit_peer * n / gn["warm_s"],
            lm=lm, lm_speedup=None if lm is None else per_fit_peer * n / lm["warm_s"],
        )  # fmt: skip
    return out


def _walkers(center, n_walkers: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return center + rng.normal(0.0, 1.0, (n_walkers, center.size))


def _emcee_run(log_prob, vectorize: bool, start, steps: int, moves, runs: int = 1):
    """emcee from ``start``, seed 0 (the same chain each run): the sampler and the median
    seconds per step over ``runs`` runs."""
    import emcee

    seconds = []
    for _ in range(runs):
        sampler = emcee.EnsembleSampler(
            start.shape[0], start.shape[1], log_prob, vectorize=vectorize, moves=moves
        )
        sampler.random_state = np.random.mtrand.RandomState(0).get_state()
        seconds.append(timed(sampler.run_mcmc, start, steps)[1] / steps)
    return sampler, float(np.median(seconds))


def bench_emcee(problem, center, steps: int) -> dict:
    from isp_jax.bayes import DEFAULT_TERM_PRIOR
    from isp_jax.bayes.emcee_driver import make_moves
    from isp_jax.bayes.logpost import make_log_posterior

    logpost = make_log_posterior(problem, (DEFAULT_TERM_PRIOR,) * problem.n_params)
    data, names = numpy_data(problem.data), problem.names
    start = _walkers(center, 32, 1)
    # what run_emcee uses: the fused DE moves (one call per step); compile outside the timing
    _emcee_run(logpost.batch, True, start, 2, make_moves("de", logpost.log_prob))
    fused, jax_s = _emcee_run(
        logpost.batch, True, start, steps, make_moves("de", logpost.log_prob), runs=3
    )
    logpost.batch(start[: start.shape[0] // 2])
    _, two_call_s = _emcee_run(logpost.batch, True, start, steps, make_moves("de"))
    peer, per_walker_s = _emcee_run(
        lambda x: peers.log_posterior(x, names, data), False, start, steps, make_moves("de"),
        runs=3,
    )  # fmt: skip
    _, broadcast_s = _emcee_run(
        lambda x: peers.log_posterior_walkers(x, names, data), True, start, steps,
        make_moves("de"),
    )  # fmt: skip
    lp_np = np.array([peers.log_posterior(x, names, data) for x in start])
    agree = np.max(np.abs(logpost.batch(start) - lp_np))
    agree_bc = np.max(np.abs(peers.log_posterior_walkers(start, names, data) - lp_np))
    # the same seed and moves: the fused chain is emcee's own DEMove chain of the numpy peer
    chain_diff = np.max(np.abs(fused.get_chain() - peer.get_chain()))
    return {
        "emcee_step": row(
            jax_s,
            per_walker_s,
            agree,
            agree_unit="max |d log p|",
            walkers=32,
            steps=steps,
            runs=3,
            chain_max_abs_diff_vs_peer=float(chain_diff),
            same_acceptance=bool(np.array_equal(fused.backend.accepted, peer.backend.accepted)),
            two_call_demove_s=two_call_s,
            speedup_two_call_demove=per_walker_s / two_call_s,
            numpy_broadcast_s=broadcast_s,
            speedup_vs_broadcast=broadcast_s / jax_s,
            agree_broadcast=float(agree_bc),
        )  # fmt: skip
    }


def _seconds_per_ess(posterior, seconds: float) -> tuple[float, float]:
    n_eff = min(posterior.diagnostics.n_eff.values())
    return seconds / n_eff, n_eff


def bench_samplers(problem, steps: int) -> dict:
    from isp_jax.bayes import sample

    burn = steps // 4
    nuts, nuts_wall = timed(sample, problem, sampler="nuts", steps=steps, burn=burn, seed=1)
    emc, emcee_wall = timed(sample, problem, sampler="emcee", steps=4 * steps, burn=steps, seed=1)
    nuts_spe, nuts_neff = _seconds_per_ess(nuts, nuts_wall)
    emcee_spe, emcee_neff = _seconds_per_ess(emc, emcee_wall)
    sd = np.std(emc.samples, axis=0)
    agree = np.max(np.abs(nuts.samples.mean(0) - emc.samples.mean(0)) / sd)
    return {
        "nuts_ess": row(
            nuts_spe,
            emcee_spe,
            agree,
            agree_unit="max |d mean|/posterior sd",
            unit="seconds per effective sample (min n_eff over terms)",
            nuts_ess_per_s=1 / nuts_spe,
            emcee_ess_per_s=1 / emcee_spe,
            nuts_wall_s=nuts_wall,
            emcee_wall_s=emcee_wall,
            nuts_n_eff=nuts_neff,
            emcee_n_eff=emcee_neff,
            nuts_converged=bool(nuts.diagnostics.converged),
            emcee_converged=bool(emc.diagnostics.converged),
        )  # fmt: skip
    }


# ------------------------------------------------------------------ surfaces


def surface_axes(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Figure 7's window: Ω from -40° to 40°, α from -20° to 20° (degrees)."""
    return np.linspace(-40.0, 40.0, n), np.linspace(-20.0, 20.0, n)


def isp_surfaces(eta_n: int, readout_n: int) -> dict:
    """Times and values of isp_jax's η and exact-readout surfaces (this process's devices)."""
    import jax

    from isp_jax.sweep import pose_surface

    omega, alpha = surface_axes(eta_n)
    _, eta_cold = timed(pose_surface, "eta", omega, alpha)
    eta_deg = pose_surface("eta", omega, alpha)
    eta_s = best_of(lambda: pose_surface("eta", omega, alpha), 3)  # as the numpy side
    omega_r, alpha_r = surface_axes(readout_n)
    _, ro_cold = timed(pose_surface, "readout_az", omega_r, alpha_r)
    ro_deg = pose_surface("readout_az", omega_r, alpha_r)
    ro_s = best_of(lambda: pose_surface("readout_az", omega_r, alpha_r), 3)
    direct_s = _direct_eta_seconds(omega, alpha)
    ref_eta = np.rad2deg(peers.eta_surface(np.deg2rad(omega), np.deg2rad(alpha)))
    ref_ro = np.rad2deg(peers.readout_az_surface(np.deg2rad(omega_r), np.deg2rad(alpha_r)))
    return {
        "devices": jax.device_count(),
        "eta_s": eta_s, "eta_first_s": eta_cold, "eta_direct_jit_s": direct_s,
        "readout_s": ro_s, "readout_first_s": ro_cold,
        "eta_agree_arcsec": float(np.max(np.abs(eta_deg - ref_eta)) * 3600.0),
        "readout_agree_arcsec": float(np.max(np.abs(ro_deg - ref_ro)) * 3600.0),
    }  # fmt: skip


def _direct_eta_seconds(omega_deg, alpha_deg) -> float:
    """η as one jitted broadcast (no sweep): what XLA's arithmetic alone costs, warm."""
    import jax
    import jax.numpy as jnp

    from isp_jax.models.eta import eta

    fn = jax.jit(lambda o, a: jnp.rad2deg(eta(o[None, :], a[:, None])))
    o, a = jnp.deg2rad(jnp.asarray(omega_deg)), jnp.deg2rad(jnp.asarray(alpha_deg))
    np.asarray(fn(o, a))
    return best_of(lambda: np.asarray(fn(o, a)), 3)


def numpy_surfaces(eta_n: int, readout_n: int, repeats: int) -> dict:
    omega, alpha = (np.deg2rad(a) for a in surface_axes(eta_n))
    omega_r, alpha_r = (np.deg2rad(a) for a in surface_axes(readout_n))
    return {
        "eta_s": best_of(lambda: np.rad2deg(peers.eta_surface(omega, alpha)), repeats),
        "readout_s": best_of(lambda: peers.readout_az_surface(omega_r, alpha_r), repeats),
    }


def surface_rows(isp: dict, ref: dict, eta_n: int, readout_n: int, suffix: str) -> dict:
    points = eta_n * eta_n
    return {
        f"eta_surface{suffix}": row(
            isp["eta_s"],
            ref["eta_s"],
            isp["eta_agree_arcsec"],
            agree_unit="arcsec",
            devices=isp["devices"],
            points=points,
            first_call_s=isp["eta_first_s"],
            isp_jax_points_per_s=points / isp["eta_s"],
            peer_points_per_s=points / ref["eta_s"],
            direct_jit_s=isp["eta_direct_jit_s"],
            readout_points=readout_n**2,
            readout_isp_jax_s=isp["readout_s"],
            readout_first_call_s=isp["readout_first_s"],
            readout_peer_s=ref["readout_s"],
            readout_speedup=ref["readout_s"] / isp["readout_s"],
            readout_agree_arcsec=isp["readout_agree_arcsec"],
        ),  # fmt: skip
        f"readout_surface{suffix}": row(
            isp["readout_s"],
            ref["readout_s"],
            isp["readout_agree_arcsec"],
            agree_unit="arcsec",
            devices=isp["devices"],
            points=readout_n**2,
            first_call_s=isp["readout_first_s"],
            what="exact azimuth readout of the ideal paper chain (pose_surface 'readout_az') "
            "against the numpy rotation-matrix chain",
        ),  # fmt: skip
    }


def surfaces_in_subprocess(side: str, eta_n: int, readout_n: int, repeats: int = 3,
                           devices: int | None = None) -> dict:  # fmt: skip
    """:func:`isp_surfaces` (``side`` "isp_jax", on ``devices`` forced CPU devices) or
    :func:`numpy_surfaces` (``side`` "numpy") in a fresh process each: a 128 MB surface's
    page faults depend on what the process allocated before (the rows run ahead of it, the
    other side's arrays), so neither side runs in the other's heap."""
    env = dict(os.environ)
    if devices:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    cmd = [sys.executable, __file__, "--surface-worker", f"{side},{eta_n},{readout_n},{repeats}"]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------ the command line


CLI_WORKER = r"""
import json, sys, time
t0 = time.perf_counter()
events = {}
import jax.monitoring
def on_duration(name, secs, **kw):
    events[name] = events.get(name, 0.0) + secs
jax.monitoring.register_event_duration_secs_listener(on_duration)
import isp_jax, isp_jax.build, isp_jax.data, isp_jax.fitting.single, isp_jax.report, isp_jax.cli
from isp_jax.cli import main
t_import = time.perf_counter() - t0
phases = {"build_and_fit": 0.0, "figures_and_report": 0.0}
def wrap(module, name, phase):
    inner = getattr(module, name)
    def timed_call(*a, **k):
        t = time.perf_counter()
        try:
            return inner(*a, **k)
        finally:
            phases[phase] += time.perf_counter() - t
    setattr(module, name, timed_call)
wrap(isp_jax.build, "build_problem", "build_and_fit")
wrap(isp_jax.fitting.single, "fit", "build_and_fit")  # the CLI imports fit from there
import isp_jax.workflows.fit
wrap(isp_jax.workflows.fit, "render_fit_folder", "figures_and_report")
from isp_jax.cli.process import start_command_process
start_command_process()  # as the isp-jax command does (isp_jax.cli.run)
t1 = time.perf_counter()
code = main(["fit", "--out", sys.argv[1]])
print(json.dumps({"code": code, "imports_s": t_import, "run_s": time.perf_counter() - t1,
                  "events": events, **phases}))
from isp_jax.cli import exit_promptly  # how the isp-jax command ends (isp_jax.cli.run)
exit_promptly(code)
"""


def cli_run(out_dir: Path, cache_dir: Path) -> dict:
    env = os.environ | {"ISP_JAX_CACHE_DIR": str(cache_dir)}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CLI_WORKER, str(out_dir)],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    ev = info.pop("events")
    return info | {
        "process_s": time.perf_counter() - t0,
        "tracing_s": ev.get("/jax/core/compile/jaxpr_trace_duration", 0.0)
        + ev.get("/jax/core/compile/jaxpr_to_mlir_module_duration", 0.0),
        "compilation_s": ev.get("/jax/core/compile/backend_compile_duration", 0.0),
        "cache_retrieval_s": ev.get("/jax/compilation_cache/cache_retrieval_time_sec", 0.0),
    }


def _fit_values(out_dir: Path) -> np.ndarray:
    params = json.loads((out_dir / "fit.json").read_text())["parameters"]
    return np.array([p["value"] for p in params.values() if p["free"]])


def peer_run(out_dir: Path) -> float:
    """Seconds of one whole process of the plain scipy script (experiments/scipy_fit_script.py)."""
    from isp_jax.data import example_grid_path

    t0 = time.perf_counter()
    cmd = [
        sys.executable,
        str(HERE / "scipy_fit_script.py"),
        str(example_grid_path()),
        str(out_dir),
    ]
    subprocess.run(cmd, capture_output=True, text=True, check=True)
    return time.perf_counter() - t0


def _peer_values(out_dir: Path) -> np.ndarray:
    params = json.loads((out_dir / "fit.json").read_text())["parameters"]
    return np.array([params[n]["value"] for n in peers_names()])


def peers_names() -> tuple[str, ...]:
    import scipy_fit_script

    return scipy_fit_script.TERMS


def _isp_values(out_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    params = json.loads((out_dir / "fit.json").read_text())["parameters"]
    names = peers_names()
    return (np.array([params[n]["value"] for n in names]),
            np.array([params[n]["stderr"] for n in names]))  # fmt: skip


def bench_cli(runs: int) -> dict:
    """``cli_cold``: ``isp-jax fit`` with an empty compilation cache (a fresh one per run);
    ``cli_warm``: with the cache the first cold run filled; each the median of ``runs``
    processes against the median of ``runs`` peer processes. The three kinds take turns
    (cold, warm, peer, cold, ...), so that the machine's drift reaches all of them alike."""
    cold, warm, peer = [], [], []
    with tempfile.TemporaryDirectory(prefix="isp_jax_bench_") as tmp:
        tmp = Path(tmp)
        for i in range(runs):
            cold.append(cli_run(tmp / f"cold{i}", tmp / f"cache{i}"))
            warm.append(cli_run(tmp / f"warm{i}", tmp / "cache0"))
            peer.append(peer_run(tmp / f"peer{i}"))
        value, stderr = _isp_values(tmp / "warm0")
        agree = float(np.max(np.abs(value - _peer_values(tmp / "peer0")) / stderr))
    peer_s = float(np.median(peer))

    def median(runs_: list[dict]) -> tuple[float, dict]:
        times = [r["process_s"] for r in runs_]
        return float(np.median(times)), runs_[int(np.argsort(times)[len(times) // 2])]

    (warm_s, warm_mid), (cold_s, cold_mid) = median(warm), median(cold)
    unit = "max |dtheta|/stderr vs the scipy script"
    return {
        "cli_warm": row(warm_s, peer_s, agree, agree_unit=unit, runs=runs, breakdown=warm_mid,
                        all_s=[r["process_s"] for r in warm], peer_all_s=peer),
        "cli_cold": row(cold_s, peer_s, agree, agree_unit=unit, runs=runs, breakdown=cold_mid,
                        all_s=[r["process_s"] for r in cold], peer_all_s=peer),
    }  # fmt: skip


def bench_design() -> dict:
    """A D-optimal design of 21 poses (paper setup, full envelope): exchange plus gradient
    refinement (isp_jax) against the exchange alone (the classical modified Fedorov);
    ``agree`` is the refinement's gain in the D criterion (log det per term, >= 0)."""
    from isp_jax.design import design

    _, exchange_s = timed(design, n_poses=21, refine_steps=0)  # compiles the model's rows
    exchanged, exchange_s = timed(design, n_poses=21, refine_steps=0)
    refined, full_s = timed(design, n_poses=21)
    paper = refined.baselines["paper_grid"].stderr_arcsec
    ratio = max(refined.result.stderr_arcsec[n] / paper[n] for n in refined.names)
    gain = exchanged.result.criterion_value - refined.result.criterion_value
    return {
        "design_21": row(
            full_s,
            exchange_s,
            gain,
            agree_unit="D gain of the refinement",
            worst_stderr_ratio_to_paper_63=ratio,
        )
    }


POINTING_RUN = HERE.parent / "tests" / "data" / "auxtel_20220406.dat"


def _katpoint_script():
    import katpoint_fit_script

    return katpoint_fit_script


def has_katpoint() -> bool:
    import importlib.util

    return importlib.util.find_spec("katpoint") is not None


def bench_pointing_fit(repeats: int) -> dict:
    """``pointing_fit_repeat`` (module docstring)."""
    import warnings

    import isp_jax
    from isp_jax.selection.selection import design, loo_rms

    def ours():
        result = isp_jax.calibrate(str(POINTING_RUN))
        loo = loo_rms(*design(result.source, result.fit.names))
        return result, result.fit.verdict.trusted, loo

    script = _katpoint_script()
    data = script.read_run(POINTING_RUN)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        script.fit(data)
        peer_s = best_of(lambda: script.fit(data), 5 * repeats)
        _, _, _, r_az, r_el = script.fit(data)
    (result, _, loo), _ = timed(ours)
    isp_s = best_of(ours, repeats)
    peer_rms = float(np.sqrt(np.mean(r_az**2 + r_el**2)))
    return {"pointing_fit_repeat": row(isp_s, peer_s, abs(_katpoint_span_rms() - peer_rms),
                                       agree_unit=AGREE_POINTING, loo_rms_arcsec=loo,
                                       terms=list(result.fit.names))}  # fmt: skip


#: katpoint's P1, P3-P8 span TPOINT's IA, CA, NPAE, AN, AW, IE, TF: the fits compared
KATPOINT_SPAN = "IA,IE,NPAE,CA,AN,AW,TF"
AGREE_POINTING = "|d sky RMS| arcsec, the same 7 terms (katpoint at the raw position)"


def _katpoint_span_rms() -> float:
    """isp_jax's sky RMS of the terms katpoint fits (not timed)."""
    import isp_jax

    return isp_jax.calibrate(str(POINTING_RUN), terms=KATPOINT_SPAN).fit_json["sky_rms_arcsec"]


def _process(command, **options) -> tuple[float, float]:
    """``(wall, cpu)`` seconds of one process: its CPU time with every descendant it waited
    for, which a loaded machine leaves closer to the truth than wall."""
    import resource

    def children() -> float:
        use = resource.getrusage(resource.RUSAGE_CHILDREN)
        return use.ru_utime + use.ru_stime

    t0, c0 = time.perf_counter(), children()
    subprocess.run(command, capture_output=True, **options)
    return time.perf_counter() - t0, children() - c0


def _pointing_cli(out_dir: Path, cache_dir: Path, *extra: str) -> tuple[float, float]:
    env = os.environ | {"ISP_JAX_CACHE_DIR": str(cache_dir)}
    command = [sys.executable, "-m", "isp_jax", "fit", str(POINTING_RUN), "--out", str(out_dir),
               "--quiet", *extra]  # fmt: skip
    return _process(command, env=env, check=False)


def _katpoint_cli(out_dir: Path) -> tuple[float, float]:
    return _process([sys.executable, "-W", "ignore", str(HERE / "katpoint_fit_script.py"),
                     str(POINTING_RUN), str(out_dir)], check=True)  # fmt: skip


def bench_pointing_cli(runs: int) -> dict:
    """``pointing_cli_warm`` (module docstring): the cache filled by a first run; the details
    add both processes' CPU seconds (``cpu_s``, ``peer_cpu_s``) and their ratio."""
    ours, peer = [], []
    with tempfile.TemporaryDirectory(prefix="isp_jax_bench_") as tmp:
        tmp = Path(tmp)
        _pointing_cli(tmp / "fill", tmp / "cache")
        for i in range(runs):
            ours.append(_pointing_cli(tmp / f"ours{i}", tmp / "cache"))
            peer.append(_katpoint_cli(tmp / f"peer{i}"))
        kat = json.loads((tmp / "peer0" / "model.json").read_text(encoding="utf-8"))
    (wall, cpu), (peer_wall, peer_cpu) = (np.asarray(t).T for t in (ours, peer))
    cpu_s, peer_cpu_s = float(np.median(cpu)), float(np.median(peer_cpu))
    return {"pointing_cli_warm": row(float(np.median(wall)), float(np.median(peer_wall)),
                                     abs(_katpoint_span_rms() - kat["sky_rms_arcsec"]),
                                     agree_unit=AGREE_POINTING, runs=runs,
                                     all_s=wall.tolist(), peer_all_s=peer_wall.tolist(),
                                     cpu_s=cpu_s, peer_cpu_s=peer_cpu_s,
                                     cpu_ratio=cpu_s / peer_cpu_s)}  # fmt: skip


def bench_terms_auto(runs: int) -> dict:
    """``pointing_terms_auto`` (module docstring)."""
    table = json.loads((HERE / "results" / "sky_model_table.json").read_text(encoding="utf-8"))
    want = {r["run"]: r for r in table["runs"]}[POINTING_RUN.stem]["methods"]["auto"]
    ours, plain = [], []
    with tempfile.TemporaryDirectory(prefix="isp_jax_bench_") as tmp:
        tmp = Path(tmp)
        _pointing_cli(tmp / "fill", tmp / "cache", "--terms", "auto")
        for i in range(runs):
            ours.append(_pointing_cli(tmp / f"auto{i}", tmp / "cache", "--terms", "auto")[0])
            plain.append(_pointing_cli(tmp / f"plain{i}", tmp / "cache")[0])
        fit = json.loads((tmp / "auto0" / "fit.json").read_text(encoding="utf-8"))
    nested = fit["sky_model"]["nested_loo_rms_arcsec"]
    return {"pointing_terms_auto": row(float(np.median(ours)), float(np.median(plain)),
                                       abs(nested - want["nested_loo_rms_arcsec"]),
                                       agree_unit="|d nested LOO| arcsec (sky_model_table)",
                                       runs=runs, all_s=ours, peer_all_s=plain)}  # fmt: skip


# ------------------------------------------------------------------ table and main


def machine() -> str:
    coretype = os.environ.get("OPENBLAS_CORETYPE")
    return (
        f"{platform.node()}: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, OPENBLAS_CORETYPE={coretype}"
    )


def print_table(results: dict) -> None:
    print(f"{'row':<20} {'isp_jax_s':>11} {'peer_s':>11} {'speedup':>9} {'agree':>10}  unit")
    for name in [r for r in ROWS if r in results] + [r for r in results if r not in ROWS]:
        r = results[name]
        print(f"{name:<20} {r['isp_jax_s']:>11.4g} {r['peer_s']:>11.4g} {r['speedup']:>9.3g} "
              f"{r['agree']:>10.3g}  {r.get('agree_unit', '')}")  # fmt: skip


def run_rows(selected, sizes: dict) -> dict:
    results = {}
    need_problem = {"single_fit_warm", "single_fit_cold", "batched_fit_1000",
                    "batched_fit_10000", "emcee_step", "nuts_ess"} & set(selected)  # fmt: skip
    if need_problem:
        _, problem, build_s = example_problem()
        results |= bench_single_fit(problem, sizes["repeats"], build_s)
        center = _center(problem)
    if {"batched_fit_1000", "batched_fit_10000"} & set(selected):
        wanted = {k: v for k, v in sizes["batch"].items() if f"batched_fit_{k}" in selected}
        results |= bench_batched(problem, wanted, sizes["peer_fits"], sizes["lm"])
    if "emcee_step" in selected:
        results |= bench_emcee(problem, center, sizes["emcee_steps"])
    if "nuts_ess" in selected:
        results |= bench_samplers(problem, sizes["sampler_steps"])
    if {"eta_surface", "eta_surface_2dev", "readout_surface"} & set(selected):
        n, m = sizes["eta_n"], sizes["readout_n"]
        ref = surfaces_in_subprocess("numpy", n, m, max(3, sizes["repeats"] // 4))
        results |= surface_rows(surfaces_in_subprocess("isp_jax", n, m), ref, n, m, "")
        if "eta_surface_2dev" in selected:
            two = surfaces_in_subprocess("isp_jax", n, m, devices=2)
            results |= surface_rows(two, ref, n, m, "_2dev")
    if {"cli_warm", "cli_cold"} & set(selected):
        results |= bench_cli(sizes["cli_runs"])
    if "design_21" in selected:
        results |= bench_design()
    if "pointing_terms_auto" in selected:
        results |= bench_terms_auto(max(1, sizes["cli_runs"] // 2))
    pointing = {"pointing_fit_repeat", "pointing_cli_warm"} & set(selected)
    if pointing and not has_katpoint():
        print(f"skipped {', '.join(sorted(pointing))}: katpoint, their peer, is not installed"
              " (pip install .[peers])")  # fmt: skip
    elif pointing:
        if "pointing_fit_repeat" in selected:
            results |= bench_pointing_fit(sizes["repeats"])
        if "pointing_cli_warm" in selected:
            results |= bench_pointing_cli(sizes["cli_runs"])
    return {k: v for k, v in results.items() if k in selected}


def _center(problem) -> np.ndarray:
    from isp_jax import fit

    return fit(problem).value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller N, same rows (< 2 min)")
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--only", metavar="ROW,...", help="run only these rows")
    parser.add_argument("--surface-worker", metavar="SIDE,ETA_N,READOUT_N,REPEATS",
                        help=argparse.SUPPRESS)  # fmt: skip
    args = parser.parse_args(argv)
    if args.surface_worker:
        side, eta_n, readout_n, repeats = args.surface_worker.split(",")
        if side == "numpy":
            print(json.dumps(numpy_surfaces(int(eta_n), int(readout_n), int(repeats))))
        else:
            import isp_jax  # noqa: F401  (float64, as every user of the package gets)

            print(json.dumps(isp_surfaces(int(eta_n), int(readout_n))))
        return 0
    import isp_jax  # noqa: F401  (float64, as every user of the package gets)

    selected = ROWS if not args.only else tuple(args.only.split(","))
    unknown = sorted(set(selected) - set(ROWS))
    if unknown:
        parser.error(f"--only: unknown rows {unknown}; valid: {', '.join(ROWS)}")
    t0 = time.perf_counter()
    results = run_rows(selected, QUICK if args.quick else FULL)
    total = time.perf_counter() - t0
    print_table(results)
    print(f"total {total:.1f} s ({'quick' if args.quick else 'full'}); machine: {machine()}")
    if args.json:
        doc = {"machine": machine(), "date": datetime.datetime.now(datetime.UTC).isoformat(),
               "mode": "quick" if args.quick else "full", "total_s": total,
               "results": results}  # fmt: skip
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
