"""``noise="auto"``: the hierarchical model's noise chosen by the evidence of the nights
(``isp_jax.selection.hierarchical.choose_noise``, ``isp_jax.selection.night_evidence``).
The evidence of each noise model against scipy quadrature of a dense Gaussian likelihood
(the means integrated out by hand, per-night noise's location through the density of the
nights' log-noise difference); the choice on simulated nights; never the refreshed
night's stars."""

from pathlib import Path

import numpy as np
import pytest
from scipy import integrate
from scipy.special import k0
from scipy.stats import halfnorm, norm

from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.selection import hierarchical as H
from isp_jax.selection.night_marginal import MU_SCALE
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"


def _two_small_nights(seed=0):
    """Two nights of 3 AuxTel stars each, the index term IA alone (1 spread, 2 noises)."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    x, _ = design(base, ("IA",))
    n = x.shape[0] // 2
    rng = np.random.default_rng(seed)
    out = []
    for start, s in ((0, 1.0), (10, 3.0)):
        rows = np.r_[start + np.arange(3), n + start + np.arange(3)]
        xn = x[rows]
        out.append((xn, xn @ (200.0 + 20.0 * rng.normal(size=1)) + s * rng.normal(size=6)))
    return out


def _dense_log_likelihood(designs, tau, s):
    """``log N(y; 0, blockdiag(tau^2 X_n X_n^T + s_n^2 I) + M^2 X X^T)`` for arrays of
    ``tau (...)`` and ``s (..., N)``: the means' prior ``N(0, M^2)`` and each night's terms
    integrated out by hand, the dense covariance factored by numpy."""
    x = np.vstack([d[0] for d in designs])
    y = np.concatenate([d[1] for d in designs])
    night = np.concatenate([np.full(d[0].shape[0], k) for k, d in enumerate(designs)])
    same = (night[:, None] == night[None, :]).astype(float)
    tau, s = np.asarray(tau, float), np.asarray(s, float)
    cov = (MU_SCALE**2 * x @ x.T + (tau**2)[..., None, None] * (x @ x.T) * same
           + np.eye(y.size) * (s[..., night] ** 2)[..., None, :])  # fmt: skip
    chol = np.linalg.cholesky(cov)
    z = np.linalg.solve(chol, np.broadcast_to(y, (*cov.shape[:-1],))[..., None])[..., 0]
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (np.sum(z**2, axis=-1) + logdet + y.size * np.log(2.0 * np.pi))


def _log_half_cauchy(log_tau, c):
    """The half-Cauchy(0, c) density of ``tau``, in ``log tau`` (Jacobian ``tau``)."""
    tau = np.exp(log_tau)
    return np.log(2.0 / (np.pi * c)) + log_tau - np.log1p((tau / c) ** 2)


def _log_trapezoid(log_f, *axes):
    """``log`` of the trapezoid rule of ``exp(log_f)`` over the grid ``axes``."""
    peak = log_f.max()
    f = np.exp(log_f - peak)
    for ax in reversed(axes):
        f = integrate.trapezoid(f, ax, axis=-1)
    return float(np.log(f) + peak)


LOG_TAU = np.linspace(np.log(0.5), np.log(3000.0), 81)
LOG_S = np.linspace(np.log(0.03), np.log(80.0), 81)


def test_shared_noise_evidence_is_the_quadrature_of_the_dense_gaussian():
    designs = _two_small_nights()
    c = H.INDEX_SPREAD_SCALE
    got = H.noise_evidence(designs, H._Layout(("IA",), 2, "shared"), np.array([c]))
    # log s flat: the density in (log tau, log s) is likelihood x half-Cauchy
    lt, ls = np.meshgrid(LOG_TAU, LOG_S, indexing="ij")
    log_f = (_dense_log_likelihood(designs, np.exp(lt), np.exp(ls)[..., None] * np.ones(2))
             + _log_half_cauchy(lt, c))  # fmt: skip
    ref = _log_trapezoid(log_f, LOG_TAU, LOG_S)
    assert abs(ref - got["log_evidence"]) < 4 * got["se"] + 0.02, (ref, got)


def test_per_night_noise_evidence_is_the_quadrature_of_the_dense_gaussian():
    """Two nights: with ``lambda`` flat, ``d = log s_1 - log s_2 ~ N(0, 2 omega^2)``, and
    omega half-normal(0, 1) integrated in closed form, ``K_0(|d| / sqrt 2) / (pi sqrt 2)``
    (checked here against scipy's quad); then (log tau, the mean log noise, d) on a grid
    (d's midpoints straddle its logarithmic peak at 0)."""
    designs = _two_small_nights()
    c = H.INDEX_SPREAD_SCALE
    got = H.noise_evidence(designs, H._Layout(("IA",), 2, "per-night"), np.array([c]))

    def density(d):
        return k0(np.abs(d) / np.sqrt(2.0)) / (np.pi * np.sqrt(2.0))

    for d in (0.3, 1.7):
        by_quad = integrate.quad(lambda w, d=d: halfnorm.pdf(w)
                                 * norm.pdf(d, 0, np.sqrt(2) * w), 0, np.inf)[0]  # fmt: skip
        assert density(d) == pytest.approx(by_quad, rel=1e-6)
    lt = np.linspace(np.log(0.5), np.log(3000.0), 25)
    mean = np.linspace(np.log(0.05), np.log(60.0), 41)
    h = 0.2
    d = h * (np.arange(-30, 30) + 0.5)
    a, m, e = np.meshgrid(lt, mean, d, indexing="ij")
    s = np.exp(np.stack([m + e / 2, m - e / 2], -1))
    log_f = (_dense_log_likelihood(designs, np.exp(a), s) + _log_half_cauchy(a, c)
             + np.log(density(e)))  # fmt: skip
    peak = log_f.max()
    f = np.exp(log_f - peak).sum(axis=-1) * h  # the midpoint rule in d
    ref = float(np.log(integrate.trapezoid(integrate.trapezoid(f, mean, axis=-1), lt)) + peak)
    assert abs(ref - got["log_evidence"]) < 4 * got["se"] + 0.03, (ref, got)


TERMS = ("IA", "IE", "CA", "AN", "AW")
MU = np.array([-280.0, -230.0, 20.0, 40.0, 65.0])
TAU = np.array([30.0, 25.0, 4.0, 2.0, 3.0])
SCALES = np.array([60.0, 60.0, 10.0, 10.0, 10.0])


def _picks(noises, sets, seed):
    """How often ``choose_noise`` picks per-night noise on ``sets`` simulated sets of
    nights (AuxTel 2022-04-06's 49 stars, terms from a known population) whose noises are
    ``noises``."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    x, _ = design(base, TERMS)
    rng = np.random.default_rng(seed)
    picks = 0
    for k in range(sets):
        designs = [(x, x @ (MU + TAU * rng.normal(size=5)) + s * rng.normal(size=x.shape[0]))
                   for s in noises]  # fmt: skip
        picks += H.choose_noise(designs, TERMS, SCALES, seed=k)["noise"] == "per-night"
    return picks


@pytest.mark.slow
def test_choice_is_shared_when_the_nights_noise_is_equal_and_per_night_when_it_differs():
    """Three nights, 20 sets each. Equal noise (2"): per-night picked on 1 of 30 sets when
    measured (log Bayes factor median -7.5); at a true rate of 5 % or less, 5 or more of 20
    has chance 0.3 %. Noise 1.4", 2", 2.8" (a factor sqrt 2 between nights): per-night
    on 30 of 30 (log Bayes factor 12-31); at a rate of 95 % or more, 17 or fewer of 20 has
    chance 7.5 %, and 16 or fewer 1.6 %."""
    assert _picks([2.0, 2.0, 2.0], 20, seed=1) <= 4
    assert _picks([1.4, 2.0, 2.8], 20, seed=2) >= 17


@pytest.mark.slow
def test_the_committed_auto_choice_is_made_on_the_training_nights_alone():
    """The AuxTel night 2022-04-06 held out: the log Bayes factor committed in
    ``forecast_coverage.json`` is the one of the three other nights (with their
    start-of-night offsets), within the importance sampling's standard errors."""
    import json

    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "experiments/results/forecast_coverage.json").read_text())
    rows = result["noise_models"]["auto"]["AuxTel"]["rows"]
    row = next(r for r in rows if r["model"] == "hierarchical"
               and r["held_out"] == "auxtel_20220406")  # fmt: skip
    runs = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob("auxtel_2020*.dat"))]
    _, terms, wide, designs, _ = H._nights(runs, None, None, 5)
    scales = np.array([H.INDEX_SPREAD_SCALE if t in wide else H.PHYSICAL_SPREAD_SCALE
                       for t in terms])  # fmt: skip
    got = H.choose_noise(designs, terms, scales, seed=0)
    se = np.hypot(*(got["evidence"][n]["se"] for n in H.NOISE_MODELS))
    assert got["noise"] == row["noise_model"] == "shared"
    assert abs(got["log_bayes_factor"] - row["noise_log_bayes_factor"]) < 4 * se + 0.05


def test_one_night_is_shared_and_an_unknown_noise_is_refused():
    designs = _two_small_nights()[:1]
    got = H.choose_noise(designs, ("IA",), np.array([60.0]))
    assert got == {"noise": "shared", "log_bayes_factor": None, "evidence": None, "nights": 1}
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    with pytest.raises(InputError, match="auto"):
        H.sample_nights([base, base], noise="bogus")
