"""The Bayesian design criterion: the criterion averaged over the prior's draws.

Its rank-update swaps and the exchange's objective against brute-force numpy (``slogdet``
and ``inv`` per draw), the zero-width prior (the local design), and an example where
averaging the criterion gives another, better design than the criterion of the averaged
information (judged also on independent draws: out of sample)."""

from dataclasses import replace

import numpy as np
import pytest

from isp_jax.design import bayesian, robust
from isp_jax.design.candidates import Candidates
from isp_jax.design.criteria import CRITERIA
from isp_jax.design.exchange import exchange, greedy_start
from isp_jax.design.plan import design
from isp_jax.design.setting import prepare

#: the criteria the exchange averages over a prior's draws by rank updates
AVERAGED = [name for name, c in CRITERIA.items() if c.averaged_over_prior]


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _brute(name: str, rows, given) -> float:
    """The mean over draws of -log det M / p (D) or trace M⁻¹ (A), by numpy per draw."""
    out = []
    for r, g in zip(rows, given, strict=True):
        m = g + np.einsum("kcp,kcq->pq", r, r)
        if name == "D":
            sign, logdet = np.linalg.slogdet(m)
            assert sign > 0
            out.append(-logdet / m.shape[0])
        else:
            out.append(np.trace(np.linalg.inv(m)))
    return float(np.mean(out))


def _random_problem(seed, draws=5, k=30, c=2, p=5):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(k, c, p))
    rows = base + 0.3 * rng.normal(size=(draws, k, c, p))  # the rows change with the truth
    given_rows = rng.normal(size=(draws, 2, c, p))
    given = np.einsum("skcp,skcq->spq", given_rows, given_rows)
    return rows, given, rng


def test_d_and_a_are_averaged_over_a_prior_e_and_g_take_the_mean_information():
    assert AVERAGED == ["D", "A"]


@pytest.mark.parametrize("name", AVERAGED)
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("n", [3, 4])
def test_rank_update_swaps_equal_brute_force_per_draw(name, seed, n):
    """5 terms, 2 readouts a pose: with 4 poses through the design without the leaving
    pose, with 3 (that design singular) through the 4 x 4 update of the whole design."""
    rows, given, rng = _random_problem(seed)
    given[:] = 0.0
    design = rng.choice(rows.shape[1], n, replace=False)
    state = bayesian.DrawState(CRITERIA[name], bayesian.PriorDraws.of(rows, given), design)
    np.testing.assert_allclose(state.value, _brute(name, rows[:, design], given), rtol=1e-12)
    for i in range(len(design)):
        ok = np.ones(rows.shape[1], dtype=bool)
        ok[np.delete(design, i)] = False
        got = state.swaps(i, ok)
        assert np.all(np.isinf(got[~ok]))
        for k in np.flatnonzero(ok):
            trial = design.copy()
            trial[i] = k
            np.testing.assert_allclose(got[k], _brute(name, rows[:, trial], given), rtol=1e-9)


def test_a_swap_that_makes_a_draw_singular_is_infinite():
    """Two poses of 2 readouts for 4 terms: replacing one by a copy of the other leaves
    rank 2 at every draw."""
    rows, _, _ = _random_problem(3, k=6, p=4)
    rows[:, 5] = rows[:, 0]
    given = np.zeros((rows.shape[0], 4, 4))
    state = bayesian.DrawState(CRITERIA["D"], bayesian.PriorDraws.of(rows, given), np.array([0, 1]))
    assert np.isfinite(state.value)
    assert np.isinf(state.swaps(1, np.ones(6, dtype=bool))[5])


@pytest.mark.parametrize("name", AVERAGED)
def test_exchange_on_draws_never_worsens_and_matches_brute_force(name):
    rows, given, rng = _random_problem(4, k=40)
    cand = Candidates.of(np.linspace(-1, 1, 40), np.zeros(40), rows.mean(axis=0))
    cand = cand.with_prior(bayesian.PriorDraws.of(rows, given))
    np.testing.assert_allclose(cand.info, np.einsum("skcp,skcq->kpq", rows, rows) / len(rows))
    np.testing.assert_allclose(cand.given_info, given.mean(axis=0))
    start = rng.choice(40, 6, replace=False)
    idx, value, history = exchange(cand, start, CRITERIA[name])
    assert np.all(np.diff(history) <= 0) and history[-1] < history[0]
    np.testing.assert_allclose(value, _brute(name, rows[:, idx], given), rtol=1e-10)


def _box(half, resolution=2.0):
    def make(names):
        p = len(names)
        prior = robust.Prior("box", tuple(names), np.zeros(p), np.full(p, float(half)))
        return robust.Constraints(prior, resolution, ())

    return make


def test_a_designs_prior_values_are_the_brute_force_means_over_the_draws():
    """The optimised objective on the design's draws, and the check on 256 independent
    ones, each equal to numpy slogdet per draw of the rows at those truths."""
    d = design(n_poses=10, envelope="-40:40,-40:40", restarts=2, seed=1,
               constraints=_box(820.0))  # fmt: skip
    prior = d.constraints.prior
    p = len(d.names)
    check = prior.draws(robust.N_CHECK_DRAWS, seed=1)
    for value, thetas in ((d.prior_value, prior.draw_set()), (d.prior_value_check, check)):
        rows = robust.prior_rows(d.dm, thetas, d.first_rad, d.second_rad)
        np.testing.assert_allclose(value, _brute("D", rows, np.zeros((len(thetas), p, p))),
                                   rtol=1e-12)  # fmt: skip
    np.testing.assert_allclose(d.exchange_value, d.prior_value, rtol=1e-10)
    assert d.to_json()["prior_objective"] == "mean_criterion"


def test_draw_set_is_antithetic_around_the_prior_mean():
    prior = robust.Prior("box", ("a", "b"), np.array([1.0, -2.0]), np.array([3.0, 4.0]))
    thetas = prior.draw_set(8)
    np.testing.assert_allclose(thetas[:4] + thetas[4:], np.tile(2.0 * prior.mean, (4, 1)))
    assert np.all(np.abs(thetas - prior.mean) <= prior.half)


def test_a_zero_width_prior_gives_the_local_design():
    kwargs = {"n_poses": 10, "envelope": "-40:40,-40:40", "restarts": 2, "seed": 1}
    local = design(constraints=_local(), **kwargs)
    zero = design(constraints=_box(0.0), **kwargs)
    np.testing.assert_allclose(np.sort(zero.first_rad), np.sort(local.first_rad), atol=1e-12)
    np.testing.assert_allclose(np.sort(zero.second_rad), np.sort(local.second_rad), atol=1e-12)
    np.testing.assert_allclose(zero.prior_value, local.result.criterion_value, rtol=1e-9)
    np.testing.assert_allclose(zero.prior_value_check, zero.prior_value, rtol=1e-9)


def _local(resolution=2.0):
    def make(names):
        return robust.Constraints(None, resolution, ())

    return make


@pytest.fixture(scope="module")
def wide_prior():
    """An alt-az mount (no readout field), 8 poses, every term within +-2 deg: the rows
    change enough over the prior that the two objectives choose different poses."""
    return prepare("altaz", "kinematic", None, 1.0, "-180:180,0:80", None, _box(7200.0))


def test_averaging_the_criterion_beats_the_criterion_of_the_mean_information(wide_prior):
    dm, cand, constraints = wide_prior.dm, wide_prior.candidates, wide_prior.constraints
    d_optimal = CRITERIA["D"]
    start = greedy_start(cand, 8, d_optimal, None, 0.0, np.random.default_rng(0))
    mean_only = replace(cand, draws=None)  # the mean information, without the draws
    old = exchange(mean_only, start, d_optimal)[0]  # the E[M] design: log det of the mean
    new = exchange(cand, start, d_optimal)[0]
    assert set(old.tolist()) != set(new.tolist())
    p = len(dm.names)
    thetas = constraints.prior.draws(robust.N_CHECK_DRAWS, seed=1)
    rows = robust.prior_rows(dm, thetas, cand.first, cand.second)
    for draw_rows in (cand.draws.rows, rows):  # the optimised draws, then independent ones
        zero = np.zeros((len(draw_rows), p, p))
        assert _brute("D", draw_rows[:, new], zero) < _brute("D", draw_rows[:, old], zero) - 0.01
