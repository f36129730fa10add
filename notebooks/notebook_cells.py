"""The cells of tutorials 2 to 4 (``make_notebooks.py`` writes and executes them).

Each notebook is a list of ``("md" | "code", text)``; public API only (``import isp_jax
as ij``, ``isp_jax.design`` and the command line).
"""

NB02 = [
    (
        "md",
        """\
# 2. Calibrate a platform from your own CSV

From a file of autocollimator readings to a correction table a controller can load:

1. your grid as a CSV file,
2. the fit of the exact kinematic model, and what the grid can identify,
3. the trust verdict,
4. the residuals, pose by pose (`residuals.csv`),
5. the saved model (`model.json`), its predicted error with 68/95 % bands, and the
   correction table.

The "measurement" here is **simulated** with known error terms and 2 arcsec of
noise, so that you can see the fit recover them; with your own file, start at step 2.""",
    ),
    (
        "code",
        """\
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import isp_jax as ij""",
    ),
    (
        "md",
        """\
## 1. Your grid

One row per pose: the turntable angles in degrees (the platform's columns may be left
out: it then counter-rotates to `(-Ω, -α)`, the paper's procedure) and the two
readouts in arcsec; `#` lines are kept as provenance. The unit is part of each column
name.""",
    ),
    (
        "code",
        """\
# a scratch folder to work in, removed when the kernel stops
SCRATCH = tempfile.TemporaryDirectory(prefix="isp_jax_tutorial_")
os.chdir(SCRATCH.name)
folder = Path(".")
truth = {"ac_zero_az": -820.0, "ac_zero_el": 60.0, "platform_az_zero": -180.0,
         "platform_el_zero": -300.0, "platform_az_tilt_x": 420.0,
         "platform_az_tilt_y": -240.0, "platform_el_tilt_y": 300.0}
path = folder / "my_grid.csv"
ij.write_grid(path, ij.simulate_grid(truth_arcsec=truth, noise_arcsec=2.0, seed=3))
print("\\n".join(path.read_text().splitlines()[:8]))""",
    ),
    ("md", "## 2. Read it and fit the exact model"),
    (
        "code",
        """\
grid = ij.read_grid(path)
print(grid.n_poses, "poses; channels", grid.channels)
result = ij.fit(ij.build_problem(grid, model="kinematic", sigma_arcsec=2.0))
print(f"{result.problem.model}: converged={result.converged}, {result.iterations} iterations")
print(f"{'term':20s} {'value':>9s} {'stderr':>7s} {'truth':>7s}")
for name, value, err in zip(result.names, result.value, result.stderr, strict=True):
    print(f"{name:20s} {value:9.1f} {err:7.1f} {truth.get(name, 0.0):7.1f}")""",
    ),
    (
        "md",
        """\
Every term lands within a couple of standard errors of the truth. The tilts are known
to an arcsecond or two, the zero offsets only to about ten: a platform's encoder zero
and the autocollimator's zero in the same channel shift every readout nearly alike, so
the grid fixes their sum well and each one poorly. A term that the grid cannot separate
at all is named: on this chain the mounting rotation `mount_z` is the same as the
platform's azimuth zero.""",
    ),
    (
        "code",
        """\
print(result.identifiability.verdict)
bad = ij.fit(ij.build_problem(grid, free=["platform_az_zero", "mount_z", "ac_zero_el"]))
print(bad.identifiability.verdict)
print(bad.identifiability.suggestion)""",
    ),
    (
        "md",
        """\
## 3. Can the result be trusted?

Every fit ends with a plausibility verdict (`fit.json`'s `"verdict"`, exit code 3 of
`isp-jax fit` when it is not trusted). It checks convergence, identifiability, that
each term is determined (standard error at most 60 arcsec unless you say otherwise),
that no term leaves the small-angle domain, that the model explains the data and that
the scatter matches a stated noise.""",
    ),
    (
        "code",
        """\
print(result.verdict.text())
print(result.to_json()["verdict"])
print("the free set with mount_z: trusted =", bad.verdict.trusted)
print("  reason:", bad.verdict.reasons[0][:150])""",
    ),
    (
        "md",
        """\
## 4. The residuals, pose by pose

After the fit the residuals (observed minus model) should look like the noise, with
no pattern left over the grid.""",
    ),
    (
        "code",
        """\
omega = np.rad2deg(grid.commands["turntable_az"])
alpha = np.rad2deg(grid.commands["turntable_el"])
channels = result.problem.channels  # "az" or "el" of each residual
fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
for ax, channel in zip(axes[:2], ("az", "el"), strict=True):
    r = result.residuals[channels == channel]
    points = ax.scatter(omega, alpha, c=r, cmap="RdBu_r", vmin=-6, vmax=6)
    ax.set(title=f"{channel} residual (arcsec)", xlabel="Ω (deg)", ylabel="α (deg)")
fig.colorbar(points, ax=axes[:2])
axes[2].hist(result.residuals, bins=20)
axes[2].set(title=f"all residuals: rms {np.sqrt(np.mean(result.residuals**2)):.2f} arcsec",
            xlabel="arcsec")
plt.show()""",
    ),
    (
        "md",
        """\
`isp-jax fit` writes the same residuals as `residuals.csv` (one row per pose, the
file's line beside it), with `fit.json`, `model.json`, the report and its figures:""",
    ),
    (
        "code",
        """\
run = subprocess.run(
    [sys.executable, "-m", "isp_jax", "fit", str(path), "--sigma-arcsec", "2",
     "--out", str(folder / "calib")],
    capture_output=True, text=True, check=True,
)
print(run.stdout)
print(sorted(p.name for p in (folder / "calib").iterdir()))
rows = (folder / "calib" / "residuals.csv").read_text().splitlines()
print("\\n".join(line[:110] for line in rows[:4]))""",
    ),
    (
        "md",
        """\
## 5. The saved model, its bands, and the correction table

`ij.load_model` reads `model.json` back: the setup, every term and the covariance, no
data needed. `predict` gives the error after calibration with its 68 % and 95 % bands
(here by linear propagation of the covariance); `correct` solves the platform's
commands that make the calibrated platform read the autocollimator's zero at each
turntable pose: the correction table.""",
    ),
    (
        "code",
        """\
model = ij.load_model(folder / "calib" / "model.json")
w, a = np.meshgrid(np.deg2rad([-30.0, -15.0, 0.0, 15.0, 30.0]), np.deg2rad([-10.0, 10.0]))
turntable = {"turntable_az": w.ravel(), "turntable_el": a.ravel()}
pred = model.predict(turntable, uncertainty=True)
corr = model.correct(np.zeros(w.size), np.zeros(w.size), turntable)
print(f"{'Ω':>5} {'α':>5} {'error az':>9} {'95 % band':>20} {'platform_az':>12} "
      f"{'platform_el':>12} status")
for i in range(w.size):
    band = f"[{pred.bands['az']['lo95'][i]:7.1f}, {pred.bands['az']['hi95'][i]:7.1f}]"
    print(f"{np.rad2deg(w.ravel()[i]):5.0f} {np.rad2deg(a.ravel()[i]):5.0f} "
          f"{pred.error_az[i]:9.1f} {band:>20} "
          f"{np.rad2deg(corr.commands['platform_az'][i]):12.5f} "
          f"{np.rad2deg(corr.commands['platform_el'][i]):12.5f} {corr.status[i]}")
reached = model.predict(corr.commands)
print("largest |calibrated readout| at the corrected commands:",
      f"{np.abs(reached.readout_az).max() / ij.ARCSEC:.1e} arcsec")""",
    ),
    (
        "md",
        """\
The 95 % band grows outside the measured ±20° of azimuth: the correction is an
extrapolation there. The command line writes the same table from a CSV of targets
(`isp-jax correct model.json --targets targets.csv --out commands.csv`) and the
predicted errors over a grid (`isp-jax predict model.json --grid=-40:40:5,-30:30:5
--out table.csv`); see the guide "Apply a calibration".""",
    ),
]

NB03 = [
    (
        "md",
        """\
# 3. Design a calibration

Which poses should you measure? A grid of 63 poses is the paper's choice, not an
optimal one. `isp_jax.design` chooses `N` poses that identify the free terms best for
a given readout noise: an exchange over a fine candidate set (modified Fedorov), then a
gradient refinement of the angles through the exact model. It predicts each term's
standard error before anything is measured, beside two baselines: the paper's 63 poses
and `N` poses spread uniformly over the same envelope.""",
    ),
    (
        "code",
        """\
import matplotlib.pyplot as plt
import numpy as np

import isp_jax as ij
import isp_jax.design as ijd""",
    ),
    (
        "md",
        """\
## 1. A D-optimal plan of 21 poses

The turntable may go to ±30° in azimuth and ±20° in elevation; the autocollimator reads
2 arcsec of noise per readout. The free terms are the kinematic model's default set.""",
    ),
    (
        "code",
        """\
plan = ijd.design(setup="paper", n_poses=21, envelope="-30:30,-20:20", noise_arcsec=2.0,
                  criterion="D", seed=0)
paper, uniform = plan.baselines["paper_grid"], plan.baselines["uniform"]
print(f"{'term':20s} {'design (21)':>12s} {'paper (63)':>11s} {'uniform (21)':>13s}")
for name in plan.names:
    print(f"{name:20s} {plan.result.stderr_arcsec[name]:12.2f} "
          f"{paper.stderr_arcsec[name]:11.2f} {uniform.stderr_arcsec[name]:13.2f}")
print(f"{'largest error (1σ)':20s} {plan.result.max_error_arcsec:12.2f} "
      f"{paper.max_error_arcsec:11.2f} {uniform.max_error_arcsec:13.2f}")
print("refined by the gradient step:", plan.refined)""",
    ),
    (
        "md",
        """\
Twenty-one well-placed poses determine every term better than the paper's 63 poses
in the same envelope, and the largest predicted error after compensation is half
theirs. Where it puts them:""",
    ),
    (
        "code",
        """\
w0, a0 = (np.rad2deg(x) for x in ij.paper_poses())
fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(w0, a0, "o", mfc="none", color="0.6", label="paper's 63 poses")
ax.plot(np.rad2deg(plan.first_rad), np.rad2deg(plan.second_rad), "o", color="tab:red",
        label="D-optimal 21")
ax.add_patch(plt.Rectangle((-30, -20), 60, 40, fill=False, ls="--", color="k"))
ax.set(xlabel="turntable azimuth Ω (deg)", ylabel="turntable elevation α (deg)",
       title="the plan over the envelope")
ax.legend(loc="upper center", ncols=2, fontsize=8)
plt.show()""",
    ),
    (
        "md",
        """\
## 2. Measure the plan (simulated) and fit it

`plan.grid()` is the plan as a grid with empty readouts (`isp-jax design` writes it as
`design.csv`, ready to fill in). Here the readouts are simulated with known terms and
the same 2 arcsec of noise; the fit's standard errors should match the prediction.""",
    ),
    (
        "code",
        """\
truth = {"ac_zero_az": -820.0, "ac_zero_el": 60.0, "platform_az_zero": -180.0,
         "platform_el_zero": -300.0, "platform_az_tilt_x": 420.0,
         "platform_az_tilt_y": -240.0, "platform_el_tilt_y": 300.0,
         "platform_el_tilt_z": 180.0}
measured = ij.simulate_grid(truth_arcsec=truth, noise_arcsec=2.0, seed=4,
                            poses=(plan.first_rad, plan.second_rad))
result = ij.fit(ij.build_problem(measured, free=list(plan.names), sigma_arcsec=2.0))
print("verdict trusted:", result.verdict.trusted)
print(f"{'term':20s} {'predicted':>9s} {'fitted':>7s} {'value':>8s} {'truth':>7s}")
for name, value, err in zip(result.names, result.value, result.stderr, strict=True):
    print(f"{name:20s} {plan.result.stderr_arcsec[name]:9.2f} {err:7.2f} {value:8.1f} "
          f"{truth[name]:7.1f}")""",
    ),
    (
        "md",
        """\
The fitted standard errors differ from the prediction only by the scatter of one
campaign's residual variance (the project checks the prediction over 1,000 simulated
campaigns: within a few percent).

## 3. Other questions a design answers

- **How many poses do I need?** `ijd.smallest_design(target_arcsec, ...)` (or
  `isp-jax design --target-arcsec T`) searches the smallest `N` whose every standard
  error is at most `T`.
- **What to measure next?** `given=grid` (`--given GRID.csv`) plans the `N` most
  informative poses to add to those already measured.
- **Another criterion**: `A` (the sum of the variances), `E` (the worst direction) or
  `G` (the largest predicted error over the envelope after compensation).""",
    ),
    (
        "code",
        """\
for criterion in ("A", "G"):
    other = ijd.design(setup="paper", n_poses=21, envelope="-30:30,-20:20",
                       noise_arcsec=2.0, criterion=criterion, restarts=3, seed=0)
    worst = max(other.result.stderr_arcsec.values())
    print(f"{criterion}-optimal: largest standard error {worst:.2f} arcsec, largest "
          f"predicted error over the envelope {other.result.max_error_arcsec:.2f} arcsec")""",
    ),
]

NB04 = [
    (
        "md",
        """\
# 4. Telescope pointing on the MMT run

A real pointing run: 80 stars observed by the MMT Observatory's 6.5 m telescope on
2021-08-21 (`docs/data/mmt_k_and_e_20210821.dat`, from MMTObservatory/pytelpoint,
BSD-3-Clause). We fit TPOINT's standard terms and compare with the published
coefficients, add harmonics and a fixed term, let `--terms stepwise` choose a model by
leave-one-star-out RMS and score the choice out of sample, read the `.mod` file it
writes, fit the exact kinematic alt-az chain, and sample the posterior.

The notebook runs from the `notebooks/` folder of the checkout.""",
    ),
    (
        "code",
        """\
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import isp_jax as ij

# the run shipped with the package, found wherever isp_jax is installed
SHIPPED = ij.example_run_path()
# a scratch folder to work in, removed when the kernel stops
SCRATCH = tempfile.TemporaryDirectory(prefix="isp_jax_pointing_")
os.chdir(SCRATCH.name)
RUN_FILE = Path(shutil.copy(SHIPPED, "mmt_k_and_e_20210821.dat"))
folder = Path(".")""",
    ),
    (
        "md",
        """\
## 1. The run

TPOINT counts azimuth from South; the reader converts it once to the true azimuth,
North = 0, East = 90 (`A_N = 180° - A_S`).""",
    ),
    (
        "code",
        """\
run = ij.read_tpoint(RUN_FILE)
print(run.caption, "|", len(run.obs_az), "stars | latitude", run.site["latitude_deg"])
fig, ax = plt.subplots(subplot_kw={"projection": "polar"}, figsize=(4, 4))
ax.set_theta_zero_location("N")
ax.set_theta_direction(-1)  # East at 90°, clockwise: the compass
ax.plot(run.obs_az, 90 - np.rad2deg(run.obs_el), "*", color="tab:orange")
ax.set_rmax(90)
ax.set_title("the 80 stars (zenith at the centre)")
plt.show()""",
    ),
    (
        "md",
        """\
## 2. The eight standard terms, against the published fit""",
    ),
    (
        "code",
        """\
published = {"IA": 1209.2612, "IE": -2.9933, "NPAE": -3.4724, "CA": -5.9455,
             "AN": 2.4950, "AW": -10.3347, "TF": 21.4118, "TX": -2.7165}
problem = ij.build_problem(run, model="tpoint")
result = ij.fit(problem)
r = result.residuals
n, m = len(run.obs_az), len(result.names)
for name, value, err in zip(result.names, result.value, result.stderr, strict=True):
    print(f"{name:5s} {value:10.3f} ± {err:5.3f}   published {published[name]:10.4f}")
print(f"sky RMS {np.sqrt(np.sum(r**2) / n):.3f} arcsec, "
      f"popn SD {np.sqrt(np.sum(r**2) / (n - m)):.3f} arcsec")""",
    ),
    (
        "md",
        """\
## 3. More terms: harmonics and fixed terms

`free` takes any TPOINT term, the generic harmonics too (`HASA2`: a result in azimuth,
`sin 2A`; `HESE3`: in elevation, `sin 3E`). On the command line `--terms ...,=NAME`
holds a term fixed (written with `=` in `model.mod`); `build_problem` takes no `fixed=`
for pointing runs: leave the term out of `free`.""",
    ),
    (
        "code",
        """\
more = ij.fit(ij.build_problem(run, model="tpoint", free=[*published, "HASA2", "HESE3"]))
rm = more.residuals
print({name: round(float(v), 3) for name, v in zip(more.names, more.value, strict=True)})
print(f"sky RMS {np.sqrt(np.sum(rm**2) / n):.3f} arcsec with {len(more.names)} free terms")""",
    ),
    (
        "md",
        """\
## 4. Let the data choose: `--terms stepwise`

Stepwise selection (forward, with backward elimination after each addition) from IA, IE
over the standard terms, the single-factor harmonics and the two-factor products such as
`HSCA5CE8`, all up to multiple 8 (`--harmonic-order`, `--no-harmonic-products`), scored by
the exact leave-one-star-out (LOO) RMS: each star predicted by the model fitted to the
other 79. An addition is kept only when it lowers the mean squared LOO error by more than
a threshold in paired standard errors over the stars: one for a standard term, and for a
harmonic the Bonferroni quantile over the harmonic candidates (3.85 for the 848 of order
8), since the best of so many lowers the LOO by chance. The selected model's own LOO is
optimistic (the search minimised it), so `--terms stepwise` also scores the whole procedure
out of sample: the selection redone without each star, which then predicts that star
(nested LOO, `nested_loo_rms_arcsec` in `fit.json`), beside the standard terms' LOO; the
verdict is not trusted when the selection predicts worse than the standard terms.
`fit.json` keeps the whole path, and `model.mod` the chosen model in TPOINT's format.""",
    ),
    (
        "code",
        """\
out = folder / "auto"
done = subprocess.run([sys.executable, "-m", "isp_jax", "fit", str(RUN_FILE), "--terms",
                       "stepwise", "--out", str(out)], capture_output=True, text=True, check=True)
print("\\n".join(line for line in done.stdout.splitlines()  # the summary, not this
                 if not line.startswith(("files written to", "report:"))))  # scratch folder
auto = json.loads((out / "fit.json").read_text())
print(f"{auto['selection_n_candidates']} candidates besides IA, IE: harmonics to multiple "
      f"{auto['selection_harmonic_order']}, products {auto['selection_harmonic_products']}")
print(f"out of sample: nested LOO {auto['nested_loo_rms_arcsec']:.3f} arcsec, the standard "
      f"terms' LOO {auto['standard_loo_rms_arcsec']:.3f} arcsec")
path = auto["selection_path"]
for step in path:
    print(f"{step['step']:3d} {step['action']:>6} {step['term']:>8}  {step['n_terms']:2d} terms"
          f"  LOO {step['loo_rms_arcsec']:6.3f}  sky {step['sky_rms_arcsec']:6.3f} arcsec")""",
    ),
    (
        "code",
        """\
fig, ax = plt.subplots(figsize=(6, 3.4))
ax.plot([s["n_terms"] for s in path], [s["loo_rms_arcsec"] for s in path], "o-",
        label="leave-one-star-out RMS")
ax.plot([s["n_terms"] for s in path], [s["sky_rms_arcsec"] for s in path], "s--",
        label="sky RMS (in sample)")
ax.set(yscale="log", xlabel="terms in the model", ylabel="arcsec",
       title="the selection path on the MMT run")
ax.legend()
plt.show()
print((out / "model.mod").read_text())""",
    ),
    (
        "md",
        """\
On 80 stars the rule keeps few terms, and the selection redone without each star predicts
it about as well as the eight standard terms (the two figures printed above): the data of
one night do not ask for more. Carried to other nights of the same telescope, harmonics
buy nothing either (the terms themselves change between nights: the documentation's
"What was verified" page). The `.mod`
file is a model like any other:""",
    ),
    (
        "code",
        """\
mod = ij.load_model(out / "model.mod")
print(mod.kind, len(mod.names), "terms")
applied = subprocess.run([sys.executable, "-m", "isp_jax", "apply", str(out / "model.mod"),
                          str(RUN_FILE), "--out", str(folder / "applied")],
                         capture_output=True, text=True, check=True)
print(applied.stdout)""",
    ),
    (
        "md",
        """\
## 5. The exact kinematic alt-az chain

The mount as a chain of two joints (azimuth, elevation) with zero offsets and axis
tilts, fitted on the same stars. Its azimuth zero offset is TPOINT's IA with the
opposite sign (the two models count the offset from opposite sides); the
documentation's "What was verified" page states the full mapping to TPOINT names, which
agrees with the linear fit to 0.001″.""",
    ),
    (
        "code",
        """\
exact = ij.fit(ij.build_problem(run, model="kinematic"))
for name, value, err in zip(exact.names, exact.value, exact.stderr, strict=True):
    print(f"{name:16s} {value:10.3f} ± {err:.3f} arcsec")""",
    ),
    (
        "md",
        """\
## 6. The posterior

emcee from the least-squares fit, with the noise of each channel sampled. The corner
plot below is drawn here from `posterior.samples`.""",
    ),
    (
        "code",
        """\
posterior = ij.sample(problem, start=result, noise="sampled", walkers=32, steps=2500,
                      burn=500, seed=1)
print(posterior.diagnostics.message)
for name, row in posterior.summary().items():
    print(f"{name:9s} median {row['median']:10.3f}  68 % [{row['lo68']:10.3f}, "
          f"{row['hi68']:10.3f}]  Laplace ± {row['laplace_stderr'] or float('nan'):.3f}")""",
    ),
    (
        "code",
        """\
shown = ["CA", "NPAE", "AN", "AW"]
cols = [posterior.names.index(s) for s in shown]
x = posterior.samples[:, cols][::5]
fig, axes = plt.subplots(4, 4, figsize=(7.5, 7.5))
for i in range(4):
    for j in range(4):
        ax = axes[i, j]
        if j > i:
            ax.axis("off")
        elif i == j:
            ax.hist(x[:, i], bins=40, color="tab:blue")
            ax.set_yticks([])
        else:
            ax.plot(x[:, j], x[:, i], ",", alpha=0.3)
        if i == 3:
            ax.set_xlabel(f"{shown[j]} (arcsec)")
        if j == 0 and i > 0:
            ax.set_ylabel(f"{shown[i]} (arcsec)")
fig.suptitle("posterior of four MMT terms: CA and NPAE are strongly correlated")
plt.show()
print(f"correlation CA-NPAE {np.corrcoef(x[:, 0], x[:, 1])[0, 1]:+.3f}")""",
    ),
]
