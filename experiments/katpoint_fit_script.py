"""The katpoint script a pointing user would write instead of ``isp-jax fit RUN.dat`` (a
bench peer; katpoint is an optional peer: ``pip install .[peers]``).

Reads a TPOINT ALTAZ run (observed then raw azimuth and elevation per star, degrees,
azimuth South = 0; ``;`` lines masked), fits katpoint's standard terms P1 and P3-P8
(azimuth and elevation offsets, collimation, non-perpendicularity, the two tilts,
gravitational flexure: the span of TPOINT's IA, CA, NPAE, AN, AW, IE, TF) to the
offsets, weighted on the sky (azimuth sigma ``1 / cos E``, as TPOINT fits ``dA cos E``),
and writes the model and its residual RMS as JSON.

Usage: ``python experiments/katpoint_fit_script.py RUN.dat OUT_DIR``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

#: katpoint's P-numbers fitted (TPOINT's IA, CA, NPAE, AN, AW, IE, TF)
PARAMS = (1, 3, 4, 5, 6, 7, 8)
ARCSEC = np.pi / 648000


def read_run(path: Path) -> dict:
    """Observed and raw azimuth (North = 0) and elevation, radians, of the fitted stars."""
    rows = []
    for line in path.read_text(encoding="latin-1").splitlines()[1:]:
        words = line.split(";")[0].split()
        if line.strip().upper() == "END":
            break
        if len(words) >= 4 and not line.lstrip().startswith(":"):
            try:
                rows.append([float(w) for w in words[:4]])
            except ValueError:
                continue
    obs_az, obs_el, raw_az, raw_el = np.deg2rad(np.array(rows)).T
    return {"obs_az": np.pi - obs_az, "obs_el": obs_el, "raw_az": np.pi - raw_az,
            "raw_el": raw_el}  # fmt: skip


def fit(run: dict):
    """katpoint's fit of :data:`PARAMS`: the model, its standard errors and the on-sky
    residuals (arcsec) of every star."""
    import katpoint

    d_az = np.angle(np.exp(1j * (run["obs_az"] - run["raw_az"])))
    d_el = run["obs_el"] - run["raw_el"]
    model = katpoint.PointingModel()
    sigma_az = ARCSEC / np.cos(run["raw_el"])
    params, sigma = model.fit(run["raw_az"], run["raw_el"], d_az, d_el,
                              sigma_daz=sigma_az, sigma_del=np.full(d_el.shape, ARCSEC),
                              enabled_params=list(PARAMS), keep_disabled_params=True)  # fmt: skip
    fitted_az, fitted_el = model.offset(run["raw_az"], run["raw_el"])
    r_az = (d_az - fitted_az) * np.cos(run["raw_el"]) / ARCSEC
    r_el = (d_el - fitted_el) / ARCSEC
    return model, params, sigma, r_az, r_el


def main(argv=None) -> int:
    path, out = (Path(a) for a in (argv or sys.argv[1:]))
    _, params, sigma, r_az, r_el = fit(read_run(path))
    out.mkdir(parents=True, exist_ok=True)
    n, m = r_az.size, len(PARAMS)
    doc = {"params_arcsec": {f"P{p}": float(params[p - 1] / ARCSEC) for p in PARAMS},
           "stderr_arcsec": {f"P{p}": float(sigma[p - 1] / ARCSEC) for p in PARAMS},
           "sky_rms_arcsec": float(np.sqrt(np.sum(r_az**2 + r_el**2) / n)),
           "popn_sd_arcsec": float(np.sqrt(np.sum(r_az**2 + r_el**2) / (n - m)))}  # fmt: skip
    (out / "model.json").write_text(json.dumps(doc, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
