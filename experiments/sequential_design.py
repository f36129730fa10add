"""Sequential against fixed designs: poses needed to reach a target standard error.

For each simulated campaign (truth drawn uniformly within ``±PRIOR`` arcsec on every free
term of the paper setup's kinematic model, 1 arcsec readout noise, poses on a 1° lattice):

- **fixed**: :func:`isp_jax.design.plan.smallest_design` with the prior ``±PRIOR``
  (every pose readable for all errors of the prior), the fewest poses whose every
  predicted standard error is at most ``TARGET``; the same for every campaign;
- **sequential**: a robust start of ``START`` poses under the same prior, then rounds:
  simulate the readouts, fit, and plan the next ``BATCH`` poses with the fitted model as
  the prior (``isp-jax design --given measured.csv --from model.json``), until the
  predicted standard errors of all poses so far reach ``TARGET``.

Both plans are judged by the same rule, the predicted standard errors of the poses (at
zero errors, the fixed plan's rule), so the fixed plan's count is one number; the
sequential count varies with the truth and the noise. Prints, and with ``--json FILE``
writes, the pose counts of each campaign and their mean, sd, min and max; ``--workers``
runs campaigns in parallel processes. Run:
``python experiments/sequential_design.py --campaigns 24 --workers 2 --json
experiments/results/sequential_design.json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time

import numpy as np

from isp_jax import build_problem, fit
from isp_jax.apply.model import CalibrationModel
from isp_jax.data import Grid
from isp_jax.design import robust
from isp_jax.design.plan import design, evaluate, smallest_design
from isp_jax.simulate import simulate_grid

PRIOR, TARGET, NOISE, RESOLUTION = 820.0, 1.0, 1.0, 1.0
START, BATCH, MAX_ROUNDS = 9, 2, 30


def _box(names):
    return robust.Constraints(robust.prior_from_arcsec(PRIOR, names), RESOLUTION, ())


def _measure(truth, first, second, seed) -> Grid:
    return simulate_grid(truth_arcsec=truth, noise_arcsec=NOISE, seed=seed, poses=(first, second))


def sequential(truth_of, seed: int) -> dict:
    d = design(n_poses=START, constraints=_box, restarts=3, seed=seed, noise_arcsec=NOISE)
    names = d.names
    truth = truth_of(names)
    first, second = d.first_rad, d.second_rad
    rounds = []
    for k in range(MAX_ROUNDS):
        grid = _measure(truth, first, second, seed * 1000 + k)
        # the predicted standard errors of the poses measured so far (the fixed plan's rule)
        worst = float(max(evaluate(d.dm, first, second, "D", None).stderr_arcsec.values()))
        readout = float(np.max(np.abs(np.degrees([grid.readout_az, grid.readout_el]))))
        rounds.append({"n": int(first.size), "worst_stderr_arcsec": worst,
                       "largest_readout_deg": readout})  # fmt: skip
        print(f"  {first.size} poses: largest predicted standard error {worst:.3f} arcsec, "
              f"largest readout {readout:.3f} deg", flush=True)  # fmt: skip
        if worst <= TARGET:
            return {"n_poses": int(first.size), "rounds": rounds}
        result = fit(build_problem(grid, free=list(names), sigma_arcsec=NOISE))
        model = CalibrationModel.from_fit(result)

        def from_model(n, model=model):
            return robust.Constraints(robust.prior_from_model(model, n), RESOLUTION, ())

        nxt = design(n_poses=BATCH, given=grid, constraints=from_model, restarts=3, seed=seed,
                     noise_arcsec=NOISE)  # fmt: skip
        first = np.concatenate([first, nxt.first_rad])
        second = np.concatenate([second, nxt.second_rad])
    return {"n_poses": None, "rounds": rounds}


def campaign(c: int) -> dict:
    """Campaign ``c``: truth from seed ``100 + c``, the sequential plan's pose count."""
    rng = np.random.default_rng(100 + c)

    def truth_of(names):
        return dict(zip(names, rng.uniform(-PRIOR, PRIOR, len(names)), strict=True))

    start = time.perf_counter()
    seq = sequential(truth_of, seed=c)
    seq |= {"campaign": c, "seconds": round(time.perf_counter() - start, 1)}
    print(f"campaign {c}: sequential {seq['n_poses']} poses", flush=True)
    return seq


def summary(counts, n_fixed: int) -> dict:
    """Mean, sd, min and max of the sequential counts, and of the poses saved."""
    counts = np.asarray(counts, dtype=float)
    saved = n_fixed - counts
    return {"n_campaigns_reached": int(counts.size),
            "sequential_mean_n_poses": float(np.mean(counts)),
            "sequential_sd_n_poses": float(np.std(counts, ddof=1)) if counts.size > 1 else None,
            "sequential_min_n_poses": int(counts.min()),
            "sequential_max_n_poses": int(counts.max()),
            "saved_poses_mean": float(np.mean(saved)),
            "saved_poses_sd": float(np.std(saved, ddof=1)) if counts.size > 1 else None,
            "saved_poses_min": int(saved.min()), "saved_poses_max": int(saved.max())}  # fmt: skip


def _finish(out: dict, n_fixed: int, path) -> None:
    """The summary of the campaigns so far into ``out``, written to ``path`` if given."""
    counts = [s["n_poses"] for s in out["campaigns"] if s["n_poses"] is not None]
    out["n_campaigns"] = len(out["campaigns"])
    out["largest_readout_deg"] = max(r["largest_readout_deg"] for s in out["campaigns"]
                                     for r in s["rounds"])  # fmt: skip
    if counts:
        out |= summary(counts, n_fixed)
    if path:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=2)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaigns", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--fixed-n-poses", type=int, default=None,
                        help="the fixed plan's count of an earlier run")  # fmt: skip
    args = parser.parse_args(argv)
    # the campaigns start in the workers while this process plans the fixed design
    pool = multiprocessing.get_context("spawn").Pool(args.workers) if args.workers > 1 else None
    done = pool.imap_unordered(campaign, range(args.campaigns)) if pool else None
    n_fixed = args.fixed_n_poses
    if n_fixed is None:
        fixed = smallest_design(TARGET, constraints=_box, restarts=3, noise_arcsec=NOISE)
        n_fixed = fixed.result.n_poses
    print(f"fixed robust plan: {n_fixed} poses reach {TARGET:g} arcsec", flush=True)
    out = {"target_arcsec": TARGET, "prior_arcsec": PRIOR, "noise_arcsec": NOISE,
           "resolution_deg": RESOLUTION, "start": START, "batch": BATCH,
           "fixed_n_poses": n_fixed, "campaigns": []}  # fmt: skip
    for seq in done or map(
        campaign, range(args.campaigns)
    ):  # the file is rewritten after each campaign: a stopped run keeps them
        out["campaigns"] = sorted([*out["campaigns"], seq], key=lambda s: s["campaign"])
        _finish(out, n_fixed, args.json)
    if pool:
        pool.close()
    counts = [s["n_poses"] for s in out["campaigns"] if s["n_poses"] is not None]
    if counts:
        print(f"sequential {out['sequential_mean_n_poses']:.1f} +- "
              f"{out['sequential_sd_n_poses'] or 0:.1f} poses (min {min(counts)}, max "
              f"{max(counts)}) over {len(counts)} of {len(out['campaigns'])} campaigns against "
              f"{n_fixed} fixed: {out['saved_poses_mean']:+.1f} poses saved")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
