"""Monte Carlo calibration campaigns: are the standard errors of the fit honest?

Each campaign is the paper's calibration done once on a platform drawn at random:

- error terms: every term of the kinematic model's default free set on the paper's
  63-pose grid (``ac_zero_az, ac_zero_el, platform_az_zero, platform_el_zero,
  platform_el_tilt_y, platform_el_tilt_z, platform_az_tilt_x, platform_az_tilt_y``)
  drawn independently from ``Normal(0, --truth-sd-arcsec)`` (default 300 arcsec); every
  other term of the chain is 0, so the fitted model is the true one;
- readouts: the exact forward model (:func:`isp_jax.models.chain.readout`, the same
  model :func:`isp_jax.simulate.simulate_grid` reads) plus independent Gaussian noise
  of ``--noise-arcsec`` (default 5 arcsec) on each azimuth and elevation readout;
- fit: all campaigns in one :func:`isp_jax.fit_batch` call (chunks of 1,000).

Per term it reports the bias and the spread of ``fitted - truth``, the mean standard
error, and the coverage of the ±1σ and ±2σ intervals with their binomial uncertainty.
The standard errors are scaled by the residual variance ``s² = χ²/dof`` (dof = 118), so
``(fitted - truth)/stderr`` follows Student's t with 118 degrees of freedom for a linear
model: the coverage to expect is 68.1% and 95.2%, not 68.3% and 95.4%.

Writes ``monte_carlo.json`` and ``monte_carlo.png`` under ``--out``
(default ``out/experiments``).

On a cluster the same command with ``--distributed`` runs one campaign study over all
processes: each process (one per host, or one per core on CPUs) calls
``jax.distributed.initialize`` (with ``--coordinator HOST:PORT --num-processes N
--process-id I``, or nothing where JAX detects the cluster itself, e.g. under SLURM),
draws the same campaigns from the same seed, and :func:`isp_jax.fit_batch` fits each
process's share on its own devices and gathers the results; process 0 writes the
outputs. For example a million campaigns on 64 processes::

    srun -n 64 python experiments/monte_carlo.py --n 1000000 --distributed
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

ARCSEC = np.pi / 648000.0
#: per-campaign arrays of the summary, kept out of the JSON
PER_CAMPAIGN = ("z", "residual_variance")
DEFAULTS = {"n": 2000, "noise_arcsec": 5.0, "truth_sd_arcsec": 300.0, "seed": 2016}


def template_problem(noise_arcsec: float):
    """The kinematic problem of one simulated paper grid (its data is the stack's template)."""
    from isp_jax.build import build_problem
    from isp_jax.simulate import simulate_grid

    grid = simulate_grid(noise_arcsec=noise_arcsec, seed=0)
    return build_problem(grid, sigma_arcsec=noise_arcsec)


def draw_campaigns(problem, n: int, noise_arcsec: float, truth_sd_arcsec: float, seed: int):
    """``(data_stack, truth)``: ``n`` noisy grids of the problem's poses and their truths."""
    from isp_jax.models import chain

    rng = np.random.default_rng(seed)
    truth = rng.normal(0.0, truth_sd_arcsec, (n, problem.n_params))
    errors = {name: truth[:, i : i + 1] * ARCSEC for i, name in enumerate(problem.names)}
    commands = {k: np.asarray(v)[None, :] for k, v in problem.data["commands"].items()}
    az, el = (np.asarray(x) for x in chain.readout(problem.info.setup, errors, commands))
    noise = rng.normal(0.0, noise_arcsec * ARCSEC, (2, *az.shape))
    stack = dict(problem.data) | {"readout_az": az + noise[0], "readout_el": el + noise[1]}
    return stack, truth


def expected_coverage(dof: int) -> dict[str, float]:
    """Coverage of ±1σ and ±2σ for Student's t with ``dof`` degrees of freedom."""
    return {f"{k}sigma": float(stats.t.cdf(k, dof) - stats.t.cdf(-k, dof)) for k in (1, 2)}


def term_summary(error: np.ndarray, stderr: np.ndarray) -> dict:
    """Bias, spread, mean standard error and ±1σ/±2σ coverage of one term over campaigns."""
    z = error / stderr
    n = error.size
    cover = {f"coverage_{k}sigma": float(np.mean(np.abs(z) <= k)) for k in (1, 2)}
    binom = {f"{key}_se": float(np.sqrt(p * (1 - p) / n)) for key, p in cover.items()}
    return {
        "bias_arcsec": float(np.mean(error)),
        "bias_se_arcsec": float(np.std(error, ddof=1) / np.sqrt(n)),
        "spread_arcsec": float(np.std(error, ddof=1)),
        "mean_stderr_arcsec": float(np.mean(stderr)),
        "spread_over_stderr": float(np.std(error, ddof=1) / np.sqrt(np.mean(stderr**2))),
        "z_mean": float(np.mean(z)),
        "z_sd": float(np.std(z, ddof=1)),
        **cover,
        **binom,
    }


def run_campaigns(
    n: int = DEFAULTS["n"],
    *,
    noise_arcsec: float = DEFAULTS["noise_arcsec"],
    truth_sd_arcsec: float = DEFAULTS["truth_sd_arcsec"],
    seed: int = DEFAULTS["seed"],
    solver: str = "lm",
    chunk_size: int = 1000,
) -> dict:
    """Simulate and fit ``n`` campaigns; the summary dict written to ``monte_carlo.json``."""
    from isp_jax import fit_batch

    problem = template_problem(noise_arcsec)
    stack, truth = draw_campaigns(problem, n, noise_arcsec, truth_sd_arcsec, seed)
    t0 = time.perf_counter()
    result = fit_batch(problem, stack, solver=solver, chunk_size=min(chunk_size, n))
    fit_s = time.perf_counter() - t0
    ok = result.converged & result.identifiable
    error, stderr = result.value[ok] - truth[ok], result.stderr[ok]
    dof = problem.n_used - problem.n_params
    return {
        "distribution": {
            "terms": f"each free term ~ Normal(0, {truth_sd_arcsec} arcsec), independent; "
            "all other terms 0",
            "noise": f"Gaussian, sd {noise_arcsec} arcsec, independent on every readout",
            "grid": f"the paper's {problem.n_used // 2} poses, both channels",
        },
        "n_campaigns": int(n), "n_used": int(np.sum(ok)), "seed": int(seed),
        "solver": solver, "fit_batch_s": fit_s, "dof": int(dof),
        "expected_coverage": expected_coverage(dof),
        "terms": {name: term_summary(error[:, i], stderr[:, i])
                  for i, name in enumerate(result.names)},
        "z": (error / stderr).tolist(),
        "residual_variance": result.residual_variance[ok].tolist(),
    }  # fmt: skip


def plot(summary: dict, path: Path) -> Path:
    """Histograms of ``(fitted - truth)/stderr`` per term against t(dof), and the coverage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["terms"])
    z = np.asarray(summary["z"])
    fig, axes = plt.subplots(3, 4, figsize=(14, 9), constrained_layout=True)
    grid = np.linspace(-4.5, 4.5, 200)
    for i, ax in enumerate(axes.flat[: len(names)]):
        ax.hist(z[:, i], bins=40, range=(-4.5, 4.5), density=True, color="0.7")
        ax.plot(grid, stats.t.pdf(grid, summary["dof"]), "k-", lw=1)
        ax.set_title(names[i], fontsize=9)
        ax.set_xlabel("(fitted - truth) / stderr")
    cov = axes.flat[len(names)]
    x = np.arange(len(names))
    for k, color in ((1, "C0"), (2, "C1")):
        t = summary["terms"]
        p = [t[n][f"coverage_{k}sigma"] for n in names]
        se = [t[n][f"coverage_{k}sigma_se"] for n in names]
        cov.errorbar(x, p, yerr=se, fmt="o", color=color, label=f"±{k}σ")
        cov.axhline(summary["expected_coverage"][f"{k}sigma"], color=color, ls="--", lw=1)
    cov.set_xticks(x, [n.replace("platform_", "p_") for n in names], rotation=70, fontsize=7)
    cov.set_ylabel("coverage")
    cov.legend(fontsize=8)
    for ax in axes.flat[len(names) + 1 :]:
        ax.axis("off")
    fig.suptitle(f"{summary['n_used']} simulated campaigns, {summary['distribution']['noise']}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def print_table(summary: dict) -> None:
    exp = summary["expected_coverage"]
    print(f"{summary['n_used']}/{summary['n_campaigns']} campaigns converged and identifiable; "
          f"expected coverage (t, {summary['dof']} dof): "
          f"{exp['1sigma']:.3f} / {exp['2sigma']:.3f}")  # fmt: skip
    print(f"{'term':<22} {'bias':>8} {'spread':>8} {'stderr':>8} {'ratio':>6} "
          f"{'cov1':>6} {'cov2':>6}   (arcsec)")  # fmt: skip
    for name, t in summary["terms"].items():
        print(f"{name:<22} {t['bias_arcsec']:>8.3f} {t['spread_arcsec']:>8.3f} "
              f"{t['mean_stderr_arcsec']:>8.3f} {t['spread_over_stderr']:>6.3f} "
              f"{t['coverage_1sigma']:>6.3f} {t['coverage_2sigma']:>6.3f}")  # fmt: skip


def _initialize(coordinator, num_processes, process_id) -> None:
    """``jax.distributed.initialize`` (CPU processes talk through gloo)."""
    import jax

    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator, num_processes=num_processes, process_id=process_id)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=DEFAULTS["n"], help="campaigns (>= 1000)")
    parser.add_argument("--noise-arcsec", type=float, default=DEFAULTS["noise_arcsec"])
    parser.add_argument("--truth-sd-arcsec", type=float, default=DEFAULTS["truth_sd_arcsec"])
    parser.add_argument("--seed", type=int, default=DEFAULTS["seed"])
    parser.add_argument("--solver", default="lm", choices=("lm", "gauss_newton_fixed"))
    parser.add_argument("--out", default="out/experiments", help="folder for the JSON and PNG")
    parser.add_argument(
        "--distributed", action="store_true",
        help="run under jax.distributed: every process runs this command (module docstring)",
    )  # fmt: skip
    parser.add_argument("--coordinator", metavar="HOST:PORT", help="with --distributed")
    parser.add_argument("--num-processes", type=int, metavar="N", help="with --distributed")
    parser.add_argument("--process-id", type=int, metavar="I", help="with --distributed")
    args = parser.parse_args(argv)
    if args.n < 1000:
        parser.error("--n: a campaign study needs at least 1000 campaigns")
    explicit = (args.coordinator, args.num_processes, args.process_id)
    if any(x is not None for x in explicit) and not args.distributed:
        parser.error("--coordinator, --num-processes and --process-id go with --distributed")
    if args.distributed:
        _initialize(*explicit)
    import isp_jax  # noqa: F401  (float64)

    summary = run_campaigns(
        args.n,
        noise_arcsec=args.noise_arcsec,
        truth_sd_arcsec=args.truth_sd_arcsec,
        seed=args.seed,
        solver=args.solver,
    )
    import jax

    if jax.process_index() != 0:  # every process holds the gathered result: one writes it
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(summary, out / "monte_carlo.png")
    (out / "monte_carlo.json").write_text(
        json.dumps({k: v for k, v in summary.items() if k not in PER_CAMPAIGN}, indent=2) + "\n"
    )
    print_table(summary)
    print(f"wrote {out / 'monte_carlo.json'} and {out / 'monte_carlo.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
