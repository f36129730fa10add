"""Shared test helpers (a plain module, not a test module): simulated grids and problems.

Simulated kinematic grids come from the public :func:`isp_jax.simulate_grid`;
paper-model grids take its commands and replace the readouts by
:func:`isp_jax.models.paper_model.predict_az` at the same poses.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize as so

from isp_jax import simulate_grid
from isp_jax.data import Grid, paper_poses
from isp_jax.models.paper_model import predict_az
from isp_jax.problem import Problem
from isp_jax.units import ARCSEC

#: batch shapes every batched law is tested across
BATCH_SHAPES = [(), (1,), (5,), (3, 1, 2)]

#: the default kinematic free set of the paper setup on the paper grid
DEFAULT_PAPER_SETUP = (
    "ac_zero_az",
    "ac_zero_el",
    "platform_az_zero",
    "platform_el_zero",
    "platform_el_tilt_y",
    "platform_el_tilt_z",
    "platform_az_tilt_x",
    "platform_az_tilt_y",
)
#: a kinematic truth (arcsec) for that free set
KINEMATIC_TRUTH = dict(
    zip(DEFAULT_PAPER_SETUP, (30.0, -20.0, 15.0, 40.0, 25.0, -10.0, 12.0, -8.0), strict=True)
)
#: a paper-model truth (arcsec) for the azimuth terms of eq. 34's model
PAPER_TRUTH = {"az_zero": 40.0, "az_nonorth": -25.0, "az_collim": 10.0}


def simulated_grid(truth_arcsec=None, *, az=True, el=True, noise_arcsec=0.0, seed=0) -> Grid:
    """The paper's 63 poses read through the paper setup (``simulate_grid``), channels optional."""
    truth = KINEMATIC_TRUTH if truth_arcsec is None else truth_arcsec
    grid = simulate_grid(truth_arcsec=truth, noise_arcsec=noise_arcsec, seed=seed)
    return dataclasses.replace(
        grid,
        readout_az=grid.readout_az if az else None,
        readout_el=grid.readout_el if el else None,
        source="sim.csv",
    )


def paper_model_grid(rng=None, *, truth=None, noise_arcsec=1.0, level=False, **grid_kwargs):
    """A paper-model azimuth grid at the paper's poses (elevation readouts 0).

    ``level``: every pose at elevation 0 (tan E = 0, sec E = 1: the azimuth terms
    cannot be separated). Noise is drawn from ``rng`` (none without it).
    """
    omega, alpha = paper_poses()
    if level:
        alpha = np.zeros_like(alpha)
    truth = PAPER_TRUTH if truth is None else truth
    az = np.asarray(predict_az({k: v * ARCSEC for k, v in truth.items()}, omega, alpha, -alpha))
    if rng is not None:
        az = az + rng.normal(0.0, noise_arcsec, az.shape) * ARCSEC
    # the commands of the paper setup at these poses, as simulate_grid writes them
    grid = simulate_grid(poses=(omega, alpha))
    kwargs = {"source": "g.csv"} | grid_kwargs
    return dataclasses.replace(grid, readout_az=az, readout_el=np.zeros_like(az), **kwargs)


X = np.linspace(-1.0, 1.0, 63)
GENERIC_TRUTH = np.array([3.0, 20.0, 5.0, -7.0])


def generic_model(theta, x):
    # nonlinear in theta[2]; all four terms seen from any start with theta[1] != 0
    return theta[0] + theta[1] * jnp.sin(2.0 * x + 0.1 * theta[2]) + theta[3] * x**2


def _generic_residual_fn(theta, data):
    return data["y"] - generic_model(theta, data["x"])


def generic_problem(rng, *, outlier=None, sigma=0.5) -> Problem:
    """A 4-term nonlinear least-squares problem of 63 points, noise sd 0.5."""
    y = np.asarray(generic_model(GENERIC_TRUTH, X)) + rng.normal(0.0, 0.5, X.shape)
    if outlier is not None:
        y[outlier] += 40.0
    data = {"x": X, "y": y, "sigma": np.full(63, sigma), "mask": np.ones(63)}
    return Problem(
        names=("a", "b", "c", "d"), units=("arcsec",) * 4, residual_fn=_generic_residual_fn,
        data=data, channels=np.array(["az"] * 63), theta0=jnp.array([1.0, 10.0, 0.0, 0.0]),
        model="generic", fixed={"e": 2.0},
    )  # fmt: skip


def scipy_fit(problem, **kwargs):
    """scipy's least_squares on the same whitened residuals, with the exact (autodiff) Jacobian."""
    white_fn = jax.jit(problem.whitened)
    jac_fn = jax.jit(jax.jacfwd(problem.whitened))

    def white(theta):
        return np.asarray(white_fn(jnp.asarray(theta)))

    def jac(theta):
        return np.asarray(jac_fn(jnp.asarray(theta)))

    tight = {"xtol": 1e-15, "ftol": 1e-15, "gtol": 1e-15, "jac": jac}
    return so.least_squares(white, np.asarray(problem.theta0), **(tight | kwargs))


def run_two_processes(program: str, outs, *, timeout: float = 300.0) -> None:
    """Run ``program`` (Python source) in two processes under ``jax.distributed``.

    Each gets ``argv = [process_id, port, out]`` (``outs[process_id]``) on a free local
    port, with ``XLA_FLAGS`` cleared (one CPU device each); both must exit 0 within
    ``timeout`` seconds (a deadlock fails the test instead of hanging it).
    """
    import os
    import socket
    import subprocess
    import sys

    with socket.socket() as sock:
        sock.bind(("localhost", 0))
        port = str(sock.getsockname()[1])
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)
    procs = [
        subprocess.Popen([sys.executable, "-c", program, str(i), port, str(outs[i])], env=env)
        for i in range(2)
    ]
    try:
        assert [p.wait(timeout=timeout) for p in procs] == [0, 0]
    finally:
        for p in procs:
            p.kill()


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """``(exit code, stderr, stdout)`` of ``isp-jax ARGV`` run in this process (argparse's
    own exits included)."""
    from isp_jax.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.err, captured.out


def csv_rows(path) -> list[dict[str, str]]:
    """The data rows of a CSV table the commands write (``#`` comment lines skipped)."""
    import csv

    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def refused_in_one_line(code, err, *needles):
    """A bad input's refusal: exit 2, one line on stderr naming each of ``needles``."""
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


def snapshot(folder):
    """Every file under ``folder`` (relative path -> bytes)."""
    from pathlib import Path

    folder = Path(folder)
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def run_with_offsets(base, y):
    """``base`` (a pointing run) with raw positions such that its fitted stars' offsets are
    ``y`` (arcsec; the on-sky azimuth offsets of the stars used, then their elevation
    offsets: the residual layout of ``isp_jax.kinds.run``)."""
    used = ~np.asarray(base.masked, bool)
    n = int(used.sum())
    raw_az, raw_el = base.obs_az.copy(), base.obs_el.copy()
    raw_az[used] = base.obs_az[used] - y[:n] * ARCSEC / np.cos(base.obs_el[used])
    raw_el[used] = base.obs_el[used] - y[n:] * ARCSEC
    return dataclasses.replace(base, raw_az=raw_az, raw_el=raw_el)


def assert_collapsed_marginal_is_the_dense_gaussian(nights, tau, s, collapsed_log_marginal,
                                                    mean_posterior) -> None:  # fmt: skip
    """The nights' marginal with ``mu ~ N(0, M^2 I)`` integrated out
    (``collapsed_log_marginal``) equals scipy's dense Gaussian of the stacked nights,
    covariance ``M^2 X X^T + blockdiag(X_n T_n X_n^T + s_n^2 I)``, and ``mean_posterior``
    is the textbook posterior of the stacked linear model. ``tau``: one spread per term,
    or one row of spreads per night."""
    import pytest
    from scipy.linalg import block_diag
    from scipy.stats import multivariate_normal

    from isp_jax.selection import night_marginal as L

    tau = np.asarray(tau, float)
    per_night = tau if tau.ndim == 2 else np.broadcast_to(tau, (len(nights), tau.size))
    stats = L.night_statistics(*L.pad_nights(nights))
    got = float(collapsed_log_marginal(jnp.asarray(tau), jnp.asarray(s), stats))
    x = np.concatenate([xn for xn, _ in nights])
    y = np.concatenate([yn for _, yn in nights])
    pairs = zip(nights, per_night, s, strict=True)
    blocks = block_diag(*[xn @ np.diag(tn**2) @ xn.T + sn**2 * np.eye(yn.size)
                          for (xn, yn), tn, sn in pairs])  # fmt: skip
    dense = multivariate_normal.logpdf(y, np.zeros(y.size), L.MU_SCALE**2 * x @ x.T + blocks)
    assert got == pytest.approx(dense, rel=1e-7)
    mean, cov = (np.asarray(a) for a in mean_posterior(jnp.asarray(tau), jnp.asarray(s), stats))
    inv = np.linalg.inv(blocks)
    want_cov = np.linalg.inv(x.T @ inv @ x + np.eye(x.shape[1]) / L.MU_SCALE**2)
    np.testing.assert_allclose(cov, want_cov, rtol=1e-8)
    np.testing.assert_allclose(mean, want_cov @ x.T @ inv @ y, rtol=1e-7, atol=1e-9)
