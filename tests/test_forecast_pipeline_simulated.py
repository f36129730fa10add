"""The whole hierarchical refresh pipeline (MCMC, start-of-night offsets, the prediction of
the rest of the night) on simulated nights drawn at a known population, with offsets on their
first stars: the held-out bands hold 68 % and 95 %.

The population is MMT-like (the posterior medians of the four MMT nights in ``tests/data``,
rounded): spreads of 1-11", noise 0.8", start offsets of about 1". Sets of four nights on
the real nights' sky positions; each night held out in turn and predicted by
:func:`isp_jax.selection.hierarchical.predict_night` as the validation predicts it, with the
spreads' priors scaled by the nights' own fits (nominal) and with the fixed scales (wider). The
night, not the star, is the independent unit (its residuals share its terms' error): the
tolerance is three standard errors of the mean over nights, from the per-night spread of
the coverage under exactly calibrated bands (0.19 for 68 %, 0.08 for 95 %: nights simulated
at the MMT population and refreshed with it, as ``experiments/forecast_coverage.py``'s
calibrated spread simulates them)."""

from pathlib import Path

import numpy as np
import pytest
from helpers import run_with_offsets

from isp_jax.data import load_input
from isp_jax.selection import hierarchical as H
from isp_jax.selection.nights import HIERARCHICAL_MAX_STEPS, HIERARCHICAL_STEPS, _split
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
TERMS = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
MU = np.array([1208.0, 3.5, -1.0, -3.4, 2.1, -14.0, 5.7, -1.4, 0.0, 0.0])
TAU = np.array([5.3, 1.3, 2.4, 3.8, 2.2, 7.5, 11.4, 1.8, 1.0, 1.3])
S, K, SETS = 0.8, 5, 4
PER_NIGHT_SD = {"inside_68": 0.19, "inside_95": 0.08}


@pytest.mark.slow
def test_held_out_bands_of_the_whole_pipeline_on_nights_with_start_offsets():
    bases = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob("mmt_raw_*.dat"))]
    rng = np.random.default_rng(3)
    rows = {"nights": [], "fixed": []}
    for _ in range(SETS):
        nights = []
        for base in bases:
            x, _ = design(base, TERMS)
            x = H._with_start_offsets(x, [0, 1], K)
            y = x @ (MU + TAU * rng.normal(size=MU.size)) + S * rng.normal(size=x.shape[0])
            nights.append(run_with_offsets(base, y))
        for j, night in enumerate(nights):
            others = [r for i, r in enumerate(nights) if i != j]
            for prior, got in rows.items():
                post, row = H.predict_night(others, *_split(night, K), terms=TERMS, seed=j,
                                            steps=HIERARCHICAL_STEPS, spread_prior=prior,
                                            max_steps=HIERARCHICAL_MAX_STEPS)  # fmt: skip
                assert post.diagnostics.converged
                got.append(row)
    mean = {prior: {key: np.mean([r[key] for r in got]) for key in PER_NIGHT_SD}
            for prior, got in rows.items()}  # fmt: skip
    n = len(rows["nights"])
    # spreads' priors scaled by the nights' own fits: the bands hold their nominal rates
    for key, nominal in (("inside_68", 0.68), ("inside_95", 0.95)):
        assert mean["nights"][key] == pytest.approx(nominal, abs=3 * PER_NIGHT_SD[key] / np.sqrt(n))
    # the fixed arcsecond scales (60", 10"), far above these spreads, make them wider
    # (experiments/forecast_simulation.py: 83 % and 99.6 % on 32 such nights)
    assert mean["fixed"]["inside_68"] > mean["nights"]["inside_68"]
    assert mean["fixed"]["inside_95"] >= mean["nights"]["inside_95"]


#: per-night noise: the nights' log-noise population (MMT-like: 0.8", a factor e^0.25)
LOG_S, OMEGA = np.log(0.8), 0.25


@pytest.mark.slow
def test_held_out_bands_with_per_night_noise_on_nights_of_lognormal_noise():
    """Each night's noise drawn from a lognormal population, predicted with per-night
    noise (the refreshed night's noise a draw of the population learned from the other
    nights) and the nights-scaled spread priors: the bands hold their nominal rates within
    three standard errors of the mean over the held-out nights."""
    bases = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob("mmt_raw_*.dat"))]
    rng = np.random.default_rng(5)
    rows = []
    for _ in range(SETS):
        nights = []
        for base in bases:
            x, _ = design(base, TERMS)
            x = H._with_start_offsets(x, [0, 1], K)
            noise = np.exp(LOG_S + OMEGA * rng.normal())
            y = x @ (MU + TAU * rng.normal(size=MU.size)) + noise * rng.normal(size=x.shape[0])
            nights.append(run_with_offsets(base, y))
        for j, night in enumerate(nights):
            others = [r for i, r in enumerate(nights) if i != j]
            post, row = H.predict_night(others, *_split(night, K), terms=TERMS, seed=j,
                                        noise="per-night", spread_prior="nights",
                                        steps=HIERARCHICAL_STEPS,
                                        max_steps=HIERARCHICAL_MAX_STEPS)  # fmt: skip
            assert post.diagnostics.converged
            rows.append(row)
    for key, nominal in (("inside_68", 0.68), ("inside_95", 0.95)):
        mean = np.mean([r[key] for r in rows])
        assert mean == pytest.approx(nominal, abs=3 * PER_NIGHT_SD[key] / np.sqrt(len(rows)))
