"""The Student-t night-to-night population of the hierarchical model
(:mod:`isp_jax.selection.hierarchical`, ``population="student"``): night n's terms ``mu + tau z
/ sqrt(w_n)``, ``w_n ~ Gamma(nu/2, nu/2)``; given the ``w_n`` every night is Gaussian with its
own spreads, and an unseen night's terms are Student-t."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_collapsed_marginal_is_the_dense_gaussian, run_with_offsets
from scipy.linalg import block_diag
from scipy.stats import gamma
from scipy.stats import t as student_t

from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.selection import hierarchical as H
from isp_jax.selection import night_marginal as L
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
# compiled once per shape, as the sampler runs them (op by op one test compiled 42 programs);
# the shapes of test_hierarchical's collapsed-marginal test: the same programs
collapsed_log_marginal = jax.jit(L.collapsed_log_marginal)
mean_posterior = jax.jit(L.mean_posterior)
TERMS = ("IA", "IE", "CA", "AN", "AW")
MU = np.array([-280.0, -230.0, 20.0, 40.0, 65.0])
TAU = np.array([30.0, 25.0, 4.0, 2.0, 3.0])
NOISE = 2.0


def _logpdf(y, cov):
    """``log N(y; 0, cov)`` by a Cholesky factor (numpy)."""
    chol = np.linalg.cholesky(cov)
    z = np.linalg.solve(chol, y)
    return -0.5 * (z @ z + y.size * np.log(2 * np.pi)) - np.sum(np.log(np.diag(chol)))


def _random_nights(rng, sizes=(6, 5, 8), p=3):
    return [(rng.normal(size=(m, p)), rng.normal(size=m) * 5.0) for m in sizes]


def test_per_night_spreads_equal_the_stacked_dense_gaussian():
    """Spreads ``(N, p)``, one row per night: ``mu`` integrated out, the nights are one
    Gaussian with covariance ``M^2 X X^T + blockdiag(X_n T_n X_n^T + s_n^2 I)`` (scipy)."""
    rng = np.random.default_rng(21)
    nights = _random_nights(rng)
    tau = np.exp(rng.normal(size=(3, 3)))
    s = np.exp(rng.normal(size=3) * 0.3)
    assert_collapsed_marginal_is_the_dense_gaussian(nights, tau, s, collapsed_log_marginal,
                                                    mean_posterior)  # fmt: skip


def test_student_density_is_the_scaled_nights_plus_the_gamma_prior():
    """The sampled log-density with the Student-t population at ``(log tau, log s, log
    w)``: the nights' collapsed marginal at spreads ``tau / sqrt(w_n)``, the half-Cauchy
    spreads and ``log w_n ~`` scipy's Gamma(nu/2, rate nu/2) with its Jacobian ``w_n``,
    to one constant (compared between random points)."""
    rng = np.random.default_rng(22)
    nights = _random_nights(rng)
    terms = ("a", "b", "c")
    layout = H._Layout(terms, 3, "shared", "student", 4.0)
    assert layout.names[-3:] == ("log_w_1", "log_w_2", "log_w_3")
    scales = np.array([60.0, 10.0, 10.0])
    stats = {k: np.asarray(v) for k, v in L.night_statistics(*L.pad_nights(nights)).items()}
    data = H._data(layout, stats, scales)
    density = jax.jit(H._log_density(layout))  # one program, not one per operation

    def want(x):
        tau, s, w = np.exp(x[:3]), np.exp(x[3]), np.exp(x[4:])
        blocks = block_diag(*[xn @ np.diag(tau**2 / wn) @ xn.T + s**2 * np.eye(yn.size)
                              for (xn, yn), wn in zip(nights, w, strict=True)])  # fmt: skip
        xx = np.concatenate([xn for xn, _ in nights])
        y = np.concatenate([yn for _, yn in nights])
        lp = _logpdf(y, L.MU_SCALE**2 * xx @ xx.T + blocks)
        lp += np.sum(np.log(tau) - np.log1p((tau / scales) ** 2))
        return lp + np.sum(gamma.logpdf(w, a=2.0, scale=0.5) + np.log(w))

    points = [rng.normal(size=7) * 0.5 for _ in range(3)]
    got = [float(density(jnp.asarray(x), data)) for x in points]
    ref = [want(x) for x in points]
    np.testing.assert_allclose(np.diff(got), np.diff(ref), rtol=1e-7, atol=1e-7)


def _at_truth(population, n_draws=4000):
    """A posterior whose every draw is the truth (the unseen night's scale ``w`` drawn per
    draw): the predictive is then the population's own."""
    log_w = np.zeros(10 if population == "student" else 0)  # the nights' w at 1
    truth = np.concatenate([MU, np.log(TAU), [np.log(NOISE)], log_w])
    names = tuple(f"mu_{t}" for t in TERMS) + H._Layout(TERMS, 10, "shared", population).names
    return H.HierarchicalPosterior(
        terms=TERMS, names=names, noise="shared", per_night=("IA", "IE"), chain=None,
        log_prob=None, n_burn=0, draws=np.tile(truth, (n_draws, 1)), diagnostics=None,
        stats={}, spread_scales=np.ones(5), n_stars=(1,) * 10, population=population,
    )  # fmt: skip


def test_unseen_terms_are_student_t_with_nu_degrees_of_freedom():
    post = _at_truth("student")
    z = (post.unseen_terms() - MU) / TAU
    # 4000 x 5 draws: the 68 % and 95 % quantiles of |z| within a few percent of t(4)'s
    for q in (0.68, 0.95):
        assert np.quantile(np.abs(z), q) == pytest.approx(student_t(4).ppf(0.5 + q / 2), rel=0.05)
    assert np.all(_at_truth("normal").new_night_weight() == 1.0)


def _night(base, rng, theta):
    x, _ = design(base, TERMS)
    y = x @ theta + rng.normal(size=x.shape[0]) * NOISE  # 2n: azimuths, then elevations
    return run_with_offsets(base, y)


def test_unseen_night_bands_cover_student_nights_and_normal_bands_do_not():
    """Nights whose terms jump as a whole (one ``w`` per night, nu = 4): the Student-t
    population's bands hold 68 % and 95 % of 150 such nights' residuals; the normal
    population at the same ``tau`` holds too little in its 95 % band (the jumps' tails).
    Over seeds the means scatter by about 0.02 (68 %) and 0.01 (95 %): 3 SD tolerances;
    the normal bands' 95 % sat 0.05-0.08 below the Student-t's."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng = np.random.default_rng(23)
    thetas = [MU + TAU * rng.normal(size=5) / np.sqrt(rng.gamma(2.0, 0.5)) for _ in range(150)]
    nights = [_night(base, rng, theta) for theta in thetas]
    got = {pop: [H.predict_unseen(_at_truth(pop, 400), n) for n in nights]
           for pop in ("student", "normal")}  # fmt: skip
    inside = {pop: {k: np.mean([f[k] for f in rows]) for k in ("inside_68", "inside_95")}
              for pop, rows in got.items()}  # fmt: skip
    assert inside["student"]["inside_68"] == pytest.approx(0.683, abs=0.06)
    assert inside["student"]["inside_95"] == pytest.approx(0.954, abs=0.03)
    assert inside["normal"]["inside_95"] < inside["student"]["inside_95"] - 0.03


def test_unknown_population_and_bad_degrees_of_freedom_are_refused():
    with pytest.raises(InputError, match="population"):
        H.sample_nights([None, None], population="cauchy")
    with pytest.raises(InputError, match="student_df"):
        H.sample_nights([None, None], population="student", student_df=0.0)


@pytest.mark.slow
def test_a_night_that_jumps_as_a_whole_gets_the_smallest_scale():
    """Six nights from a normal population, one of them (the third) with all its terms 6
    spreads off: sampled with the Student-t population, that night's scale ``w`` is
    the smallest of all (its terms' spread ``tau / sqrt(w)`` the widest), the others'
    stay at the prior's bulk, and the chain converges; ``posterior.json`` says the
    population and each night's ``w``."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng = np.random.default_rng(24)
    thetas = [MU + TAU * rng.normal(size=5) for _ in range(6)]
    thetas[2] = MU + 6.0 * TAU * np.sign(rng.normal(size=5))
    nights = [_night(base, rng, theta) for theta in thetas]
    post = H.sample_nights(nights, TERMS, steps=3000, seed=2, population="student")
    assert post.diagnostics.converged, post.diagnostics.message
    w = np.median(post.parts()["w"], axis=0)
    assert np.argmin(w) == 2 and w[2] < 0.3
    assert np.all(np.delete(w, 2) > 0.3)
    out = json.loads(json.dumps(H.posterior_json(post, [f"n{k}" for k in range(6)])))
    assert out["priors"]["population"].startswith("student-t")
    assert out["nights"][2]["scale_w"]["median"] == pytest.approx(w[2])
