"""The paper model: η of eq. 34 with the sign the paper setup implies, plus gimbal terms."""

import numpy as np
import pytest

from isp_jax.data import paper_poses
from isp_jax.models import chain
from isp_jax.models.eta import eta
from isp_jax.models.paper_model import (
    AZ_SIGN,
    PAPER_TERM_CHANNEL,
    PAPER_TERMS,
    paper_term_names,
    predict_az,
    predict_el,
)


@pytest.fixture(scope="module")
def poses():
    omega, alpha = paper_poses()
    return omega, alpha


def test_eq34_sign_matches_the_exact_chain_of_the_ideal_paper_setup(poses):
    """The exact azimuth readout of an ideal platform is ``AZ_SIGN * η`` to eq. 33's accuracy."""
    omega, alpha = poses
    az, _ = chain.simulate_readout("paper", {}, chain.counter_rotated_commands(omega, alpha))
    az = np.asarray(az)
    model = AZ_SIGN * np.asarray(eta(omega, alpha))
    assert AZ_SIGN == -1.0
    big = np.abs(model) > 1e-3
    assert np.all(np.sign(az[big]) == np.sign(model[big]))
    # eq. 33 neglects a "minor error": a few percent of η over the paper's grid.
    assert np.max(np.abs(az - model)) < 0.05 * np.max(np.abs(model))
    assert np.max(np.abs(az - model)) < np.max(np.abs(az + model)) / 10


def test_eq34_zero_terms_give_signed_eta(poses):
    omega, alpha = poses
    got = predict_az({}, omega, alpha, -alpha)
    np.testing.assert_allclose(got, -np.asarray(eta(omega, alpha)), rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    "name, basis",
    [
        ("az_zero", lambda e: np.ones_like(e)),
        ("az_nonorth", np.tan),
        ("az_collim", lambda e: 1.0 / np.cos(e)),
    ],
)
def test_additive_azimuth_terms_follow_their_equations(poses, name, basis):
    omega, alpha = poses
    e = -alpha
    value = 7e-5
    got = np.asarray(predict_az({name: value}, omega, alpha, e)) - np.asarray(
        predict_az({}, omega, alpha, e)
    )
    np.testing.assert_allclose(got, value * basis(e), rtol=1e-9, atol=1e-18)


def test_elevation_channel_is_the_zero_offset(poses):
    _, alpha = poses
    np.testing.assert_allclose(predict_el({"el_zero": 3e-5}, -alpha), 3e-5, rtol=1e-15)
    np.testing.assert_allclose(predict_el({}, -alpha), 0.0)


def test_every_term_has_meaning_equation_and_channel():
    assert paper_term_names() == ("az_zero", "az_nonorth", "az_collim", "el_zero")
    for name in paper_term_names():
        meaning, equation = PAPER_TERMS[name]
        assert meaning and equation
        assert PAPER_TERM_CHANNEL[name] in ("az", "el")
        assert ("δ_A" in equation) == (PAPER_TERM_CHANNEL[name] == "az")
