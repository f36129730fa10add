"""A refreshed night's noise in the per-night-noise hierarchical model
(``isp_jax.selection.hierarchical``, module docstring): the refresh stars' own noise
conditions the night's terms on them and stays outside the noise population, and without the
noise link (``tests/test_hierarchical_noise_link.py``) the rest of the night is predicted
with a draw of that population, whatever the refresh stars' scatter. Against numpy Gaussian
conditioning, scipy's quadrature and the lognormal's distribution; end to end on simulated
nights whose first stars are repeated reads of two places (the MMT's 2025-03-26)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_with_offsets
from scipy.special import ndtr
from scipy.stats import kstest, norm

from isp_jax.data import load_input
from isp_jax.selection import hierarchical as H
from isp_jax.selection import night_marginal as L
from isp_jax.selection.nights import _split
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
TERMS = ("IA", "IE", "CA", "AN", "AW")
MU = np.array([-280.0, -230.0, 20.0, 40.0, 65.0])
TAU = np.array([30.0, 25.0, 4.0, 2.0, 3.0])
LAMBDA, OMEGA = np.log(2.0), 0.4
K = 5


def _refreshed_posterior(nights, head, log_s_refresh, n_draws=64, seed=0):
    """A per-night-noise posterior of ``nights`` plus the refresh stars ``head`` (the last
    night), its draws scattered about a known population, the refresh stars' own noise at
    ``log_s_refresh``."""
    rng = np.random.default_rng(seed)
    n = len(nights) + 1
    layout = H._Layout(TERMS, n, "per-night", refreshed=True)
    draws = np.column_stack([
        MU + rng.normal(size=(n_draws, 5)), np.log(TAU) + 0.1 * rng.normal(size=(n_draws, 5)),
        LAMBDA + 0.1 * rng.normal(size=(n_draws, n - 1)), np.full(n_draws, log_s_refresh),
        np.log(OMEGA) + 0.05 * rng.normal(size=n_draws), LAMBDA + 0.05 * rng.normal(size=n_draws),
    ])  # fmt: skip
    stats = L.night_statistics(*L.pad_nights([design(r, TERMS) for r in [*nights, head]]))
    return H.HierarchicalPosterior(
        terms=TERMS, names=tuple(f"mu_{t}" for t in TERMS) + layout.names + ("lambda",),
        noise="per-night", per_night=("IA", "IE"), chain=None, log_prob=None, n_burn=0,
        draws=draws, diagnostics=None, stats={k: np.asarray(v) for k, v in stats.items()},
        spread_scales=np.ones(5), n_stars=(1,) * n, seed=seed, meta={"refreshed": True},
    )  # fmt: skip


@pytest.fixture(scope="module")
def simulated():
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng = np.random.default_rng(3)
    x, _ = design(base, TERMS)
    nights = [run_with_offsets(base, x @ (MU + TAU * rng.normal(size=5))
                               + 2.0 * rng.normal(size=x.shape[0])) for _ in range(3)]  # fmt: skip
    night = run_with_offsets(base, x @ (MU + TAU * rng.normal(size=5))
                             + 2.0 * rng.normal(size=x.shape[0]))  # fmt: skip
    return nights, *_split(night, K)


def test_rest_of_night_prediction_equals_numpy_conditioning_on_the_refresh_stars(simulated):
    """Per draw: the terms conditioned on the refresh stars at their own noise ``s_K``
    (textbook ``(T^-1 + X^T X / s_K^2)^-1``), the other stars' variance ``x^T V x + s^2``
    with ``s`` the population draw; the mixture's PIT values and band fractions."""
    nights, head, tail = simulated
    post = _refreshed_posterior(nights, head, np.log(0.5))
    got = H.score_refreshed(post, tail)
    new = H.refreshed_night(post)
    part = post.parts()
    xa, ya = design(head, TERMS)
    xb, yb = design(tail, TERMS)
    cdf = []
    for d in range(post.draws.shape[0]):
        mu, tau, s_a, s = part["mu"][d], part["tau"][d], 0.5, new["s"][d]
        cov = np.linalg.inv(np.diag(tau**-2.0) + xa.T @ xa / s_a**2)
        mean = cov @ (mu / tau**2 + xa.T @ ya / s_a**2)
        var = np.einsum("ij,jk,ik->i", xb, cov, xb) + s**2
        cdf.append(ndtr((yb - xb @ mean) / np.sqrt(var)))
    pit = np.mean(cdf, axis=0)
    np.testing.assert_allclose(got["pit"], pit, rtol=1e-8, atol=1e-12)
    assert got["inside_68"] == pytest.approx(np.mean(np.abs(pit - 0.5) <= 0.34))
    assert got["inside_95"] == pytest.approx(np.mean(np.abs(pit - 0.5) <= 0.475))
    np.testing.assert_allclose(new["s_refresh"], 0.5)


def test_the_rest_of_the_nights_noise_is_the_populations_whatever_the_refresh_stars_scatter(
    simulated,
):
    """A posterior without the noise link, refresh stars fitted to 0.02" or scattered by 5":
    the rest of the night's noise draws are the same, and they are the lognormal ``log s ~
    N(lambda, omega^2)`` of the draws (Kolmogorov-Smirnov of ``(log s - lambda) / omega``
    against N(0, 1), 2,000 draws)."""
    nights, head, _ = simulated
    exact, loose = (_refreshed_posterior(nights, head, np.log(v), n_draws=2000)
                    for v in (0.02, 5.0))  # fmt: skip
    s_exact, s_loose = H.refreshed_night(exact)["s"], H.refreshed_night(loose)["s"]
    np.testing.assert_array_equal(s_exact, s_loose)
    part = exact.parts()
    assert kstest((np.log(s_exact) - part["lam"]) / part["omega"], norm.cdf).pvalue > 0.01
    assert np.median(s_exact) == pytest.approx(2.0, rel=0.1)
    assert exact.noise_population()["n_nights"] == 3


def test_the_refresh_stars_noise_is_outside_the_noise_populations_prior():
    """The sampled prior of a refreshed layout: the refresh stars' log-noise changes nothing,
    and the rest equals scipy's quadrature of ``prod_n N(log s_n; lambda, omega^2)`` over
    the flat ``lambda`` for the other nights alone, times the half-normal on ``omega``
    (in log omega), up to one constant."""
    from scipy.integrate import quad

    layout = H._Layout(("IA", "IE"), 4, "per-night", refreshed=True)
    prior = jax.jit(lambda x: H._log_prior(layout, x, jnp.asarray([60.0, 60.0])))
    rng = np.random.default_rng(4)
    got, want = [], []
    for _ in range(5):
        log_s, log_omega = rng.normal(size=3) * 0.7, rng.normal() * 0.5 - 0.5
        values = [float(prior(jnp.asarray(np.concatenate([[1.0, 2.0], log_s, [own],
                                                          [log_omega]]))))
                  for own in (-4.0, 0.0, 3.0)]  # fmt: skip
        assert values == pytest.approx([values[0]] * 3, abs=1e-12)
        got.append(values[0])
        omega = np.exp(log_omega)
        lam = quad(lambda m, ls=log_s, om=omega: np.prod(norm.pdf(ls, m, om)), -20, 20,
                   points=[log_s.mean()])[0]  # fmt: skip
        want.append(np.log(lam) + log_omega - 0.5 * omega**2)
    np.testing.assert_allclose(np.diff(got), np.diff(want), rtol=1e-8, atol=1e-8)


# ---------------------------------------------------------------- end to end
MMT_TERMS = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
MMT_MU = np.array([1208.0, 3.5, -1.0, -3.4, 2.1, -14.0, 5.7, -1.4, 0.0, 0.0])
MMT_TAU = np.array([5.3, 1.3, 2.4, 3.8, 2.2, 7.5, 11.4, 1.8, 1.0, 1.3])
MMT_S = 0.8


def _night_with_misfit_at_its_places(base, rng):
    """``base``'s sky positions, terms drawn from the MMT-like population with start offsets,
    and a misfit of 0.8" per place shared by the stars read there again (0.02" between
    repeated reads): the noise the terms leave at a star is a function of where it is."""
    x, _ = design(base, MMT_TERMS)
    x = H._with_start_offsets(x, [0, 1], K)
    used = ~np.asarray(base.masked, bool)
    places = np.round(np.degrees(np.c_[base.obs_az[used], base.obs_el[used]]), 2)
    _, place = np.unique(places, axis=0, return_inverse=True)
    misfit = MMT_S * rng.normal(size=(place.max() + 1, 2))
    y = x @ (MMT_MU + MMT_TAU * rng.normal(size=MMT_MU.size))
    y += np.r_[misfit[place.ravel(), 0], misfit[place.ravel(), 1]]
    return run_with_offsets(base, y + 0.02 * rng.normal(size=y.size))


@pytest.mark.slow
def test_repeated_first_stars_leave_the_refreshed_nights_noise_at_the_populations():
    """MMT 2025-03-26's first 5 stars are 2 places (read 2 and 3 times): fitted on them the
    terms leave 0.02", where the night's stars scatter by 0.8" about its terms. Held out,
    its noise for the rest of the night is the population's (within a factor 1.5 of
    0.8"; counted as a member of the noise population it came out at 0.03", omega at 1.4),
    and its 95 % band holds more than 90 % of the other stars."""
    bases = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob("mmt_raw_*.dat"))]
    rng = np.random.default_rng(8)
    nights = [_night_with_misfit_at_its_places(b, rng) for b in bases]
    head, tail = _split(nights[3], K)
    xa, ya = design(head, MMT_TERMS)
    theta, *_ = np.linalg.lstsq(xa, ya, rcond=None)
    assert np.sqrt(np.mean((ya - xa @ theta) ** 2)) < 0.1  # the refresh stars fitted at 0.02"
    post, got = H.predict_night(nights[:3], head, tail, terms=MMT_TERMS, noise="per-night",
                                seed=0, steps=2000, max_steps=32000)  # fmt: skip
    assert post.diagnostics.converged, post.diagnostics.message
    assert MMT_S / 1.5 < got["noise_arcsec"] < 1.5 * MMT_S
    assert np.median(post.parts()["s"][:, -1]) < 0.1  # the refresh stars' own noise
    assert got["inside_95"] > 0.9
