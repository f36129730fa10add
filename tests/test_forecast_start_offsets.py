"""The start-of-night offsets of the hierarchical refresh (``isp_jax.selection.hierarchical``,
``start_stars``): nights whose first stars sit off the rest of the night, as the MMT's do.
At the true population, the refreshed bands with the offsets in the model cover the rest of
simulated nights at the nominal rates; the model without them (the refresh stars taken as
the night's terms) covers too little. The draws are fixed at the truth: the algebra alone."""

from pathlib import Path

import numpy as np
import pytest
from helpers import run_with_offsets

from isp_jax.data import load_input
from isp_jax.selection import hierarchical as H
from isp_jax.selection.nights import _split
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
TERMS = ("IA", "IE", "CA", "AN", "AW")
MU = np.array([-280.0, -230.0, 20.0, 40.0, 65.0])
TAU = np.array([30.0, 25.0, 4.0, 2.0, 3.0])
OFFSET_MU, OFFSET_TAU = np.array([3.0, -2.0]), np.array([4.0, 3.0])  # arcsec, IA and IE
S, K = 2.0, 5


def _at_truth(terms, mu, tau, offsets=()):
    truth = np.concatenate([mu, np.log(tau), [np.log(S)]])
    names = (*(f"mu_{t}" for t in terms), *(f"log_tau_{t}" for t in terms), "log_s")
    return H.HierarchicalPosterior(
        terms=terms, names=names, noise="shared", per_night=("IA", "IE"), chain=None,
        log_prob=None, n_burn=0, draws=np.tile(truth, (4, 1)), diagnostics=None, stats={},
        spread_scales=np.ones(len(terms)), n_stars=(1,), start_offsets=offsets,
    )  # fmt: skip


def _refreshed(post, head, tail):
    """The refreshed prediction of ``tail`` from ``head`` at the posterior's draws."""
    x, y = design(head, post.base_terms)
    if post.start_offsets:
        x = H._with_start_offsets(x, [0, 1], K)
    xb, yb = H._later_stars(post, tail)
    part = post.parts()
    s = part["s"][:, 0]
    mean, var = H._predictive_draws(part["mu"], part["tau"], s, s, x.T @ x, x.T @ y, xb)
    return H._score(np.asarray(mean), np.asarray(var), yb)


def test_start_offsets_in_the_refresh_cover_nights_whose_first_stars_sit_off():
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    x, _ = design(base, TERMS)
    n = x.shape[0] // 2
    first = np.zeros(2 * n, bool)
    first[:K], first[n : n + K] = True, True
    with_offsets = _at_truth((*TERMS, "start_IA", "start_IE"), np.r_[MU, OFFSET_MU],
                             np.r_[TAU, OFFSET_TAU], ("start_IA", "start_IE"))  # fmt: skip
    without = _at_truth(TERMS, MU, TAU)
    rng = np.random.default_rng(11)
    found = {"with": [], "without": []}
    for _ in range(300):
        theta = MU + TAU * rng.normal(size=MU.size)
        offset = OFFSET_MU + OFFSET_TAU * rng.normal(size=2)
        y = x @ theta + first * (x[:, :2] @ offset) + S * rng.normal(size=2 * n)
        head, tail = _split(run_with_offsets(base, y), K)
        found["with"].append(_refreshed(with_offsets, head, tail))
        found["without"].append(_refreshed(without, head, tail))
    inside = {k: (np.mean([f["inside_68"] for f in v]), np.mean([f["inside_95"] for f in v]))
              for k, v in found.items()}  # fmt: skip
    # 300 nights, residuals correlated within a night: the spread of the means is about
    # 0.02 (68 %) and 0.01 (95 %)
    assert inside["with"][0] == pytest.approx(0.683, abs=0.05)
    assert inside["with"][1] == pytest.approx(0.954, abs=0.03)
    assert inside["without"][0] < inside["with"][0] - 0.1
    assert inside["without"][1] < inside["with"][1] - 0.05
