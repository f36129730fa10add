"""Encoder error terms of any TOML setup (a joint's ``encoder`` list): scale factor,
eccentricity once and twice per revolution, backlash by the direction of motion; against
an independent scipy composition of the chain, and recovered by a fit of a simulated grid
written to and read from the CSV."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import isp_jax as ij
from isp_jax.data import directions_from_history, read_grid, write_grid
from isp_jax.errors import InputError
from isp_jax.models.chain import AXES, error_names, error_terms, readout
from isp_jax.models.setups import load_setup, setup_from_dict

ARCSEC = np.pi / (180 * 3600)
DEG = np.pi / 180
SETUP = {
    "name": "yaw_pitch_encoders",
    "target": "line_of_sight",
    "joints": [
        {"name": "yaw", "axis": "z", "command": "yaw",
         "encoder": ["scale", "eccentricity", "eccentricity2", "backlash"]},
        {"name": "pitch", "axis": "x", "command": "pitch", "range_deg": [-60, 60],
         "encoder": ["scale", "eccentricity"]},
    ],
}  # fmt: skip
TRUTH = {"yaw_scale": 40.0, "yaw_ecc_cos": 12.0, "yaw_ecc_sin": -8.0, "yaw_ecc2_cos": 5.0,
         "yaw_ecc2_sin": 6.0, "yaw_backlash": 9.0, "pitch_scale": -25.0, "pitch_ecc_cos": 7.0,
         "pitch_ecc_sin": 4.0, "pitch_zero": 30.0, "yaw_zero": -50.0}  # fmt: skip


def _reference(setup, errors, commands):
    """The readout composed with scipy's Rotation, each joint at ``c + e(c)`` (by hand)."""
    out = []
    for i in range(len(commands["yaw"])):
        r = Rotation.identity()
        for j in setup.joints:
            c, e = commands[j.command][i], lambda n: errors.get(f"{j.name}_{n}", 0.0)  # noqa: B023
            error = (e("scale") * c + e("ecc_cos") * np.cos(c) + e("ecc_sin") * np.sin(c)
                     + e("ecc2_cos") * np.cos(2 * c) + e("ecc2_sin") * np.sin(2 * c))  # fmt: skip
            if j.direction_command:
                error += 0.5 * e("backlash") * commands[j.direction_command][i]
            angle = j.sign * c + e("zero") + error
            r = r * Rotation.from_rotvec(np.array(AXES[j.axis]) * angle)
        n = r.apply([0.0, 1.0, 0.0])
        out.append((np.arctan2(n[0], n[1]), np.arcsin(n[2])))
    az, el = np.array(out).T
    return az, el


def test_the_toml_key_adds_the_terms_and_refuses_unknown_ones():
    setup = setup_from_dict(SETUP)
    names = error_names(setup)
    for name in ("yaw_scale", "yaw_ecc_cos", "yaw_ecc2_sin", "yaw_backlash", "pitch_ecc_sin"):
        assert name in names and name in error_terms(setup)
    assert "pitch_backlash" not in names and setup.direction_commands == ("yaw_dir",)
    assert "yaw_scale" not in error_names("paper")  # the built-in setups are unchanged
    with pytest.raises(InputError, match="encoder"):
        setup_from_dict({**SETUP, "joints": [{**SETUP["joints"][0], "encoder": ["wobble"]}]})


def test_readout_with_encoder_errors_matches_scipy_composition():
    setup = setup_from_dict(SETUP)
    rng = np.random.default_rng(7)
    commands = {"yaw": rng.uniform(-170, 170, 20) * DEG, "pitch": rng.uniform(-50, 50, 20) * DEG,
                "yaw_dir": rng.choice([-1.0, 1.0], 20)}  # fmt: skip
    errors = {k: v * ARCSEC for k, v in TRUTH.items()}
    az, el = readout(setup, errors, commands)
    ref_az, ref_el = _reference(setup, errors, commands)
    np.testing.assert_allclose(np.asarray(az), ref_az, atol=1e-12)
    np.testing.assert_allclose(np.asarray(el), ref_el, atol=1e-12)
    # without a direction: the middle of the dead band, half way between the two
    plus = readout(setup, errors, {**commands, "yaw_dir": np.ones(20)})[0]
    minus = readout(setup, errors, {**commands, "yaw_dir": -np.ones(20)})[0]
    middle = readout(setup, errors, {k: v for k, v in commands.items() if k != "yaw_dir"})[0]
    np.testing.assert_allclose(np.asarray(middle), 0.5 * (np.asarray(plus) + np.asarray(minus)),
                               atol=1e-12)  # fmt: skip


def test_directions_from_the_command_history():
    history = directions_from_history(np.array([0.0, 10.0, 10.0, 5.0, 5.0, 20.0]))
    np.testing.assert_array_equal(history, [1.0, 1.0, 1.0, -1.0, -1.0, 1.0])
    np.testing.assert_array_equal(directions_from_history(np.zeros(3)), [0.0, 0.0, 0.0])


def _grid(tmp_path):
    """The yaw joint swept up then down (so that its backlash shows), simulated through the
    exact chain of the setup read from its TOML file."""
    toml = tmp_path / "enc.toml"
    toml.write_text(
        'name = "yaw_pitch_encoders"\ntarget = "line_of_sight"\n[[joints]]\nname = "yaw"\n'
        'axis = "z"\ncommand = "yaw"\n'
        'encoder = ["scale", "eccentricity", "eccentricity2", "backlash"]\n'
        '[[joints]]\nname = "pitch"\naxis = "x"\ncommand = "pitch"\nrange_deg = [-60, 60]\n'
        'encoder = ["scale", "eccentricity"]\n'
    )
    setup = load_setup(toml)
    yaw = np.concatenate([np.arange(-150.0, 151.0, 15.0), np.arange(142.5, -150.0, -15.0)])
    pitch = np.tile([-40.0, -15.0, 10.0, 35.0], 11)[: yaw.size]
    grid = ij.simulate_grid(setup=setup, truth_arcsec=TRUTH, noise_arcsec=0.5, seed=3,
                            poses=(yaw * DEG, pitch * DEG))  # fmt: skip
    return setup, grid


def test_the_grid_csv_carries_the_directions(tmp_path):
    """Written and read back with its ``yaw_dir`` column, and without it (the directions
    then come from the history in file order): the same grid."""
    setup, grid = _grid(tmp_path)
    assert set(np.unique(grid.directions["yaw_dir"])) == {-1.0, 1.0}
    path = write_grid(tmp_path / "grid.csv", grid, setup=setup)
    lines = path.read_text().splitlines()
    start = next(i for i, s in enumerate(lines) if not s.startswith("#"))
    assert lines[start].endswith(",yaw_dir")
    assert read_grid(path, setup) == grid
    (tmp_path / "nodir.csv").write_text(
        "\n".join(lines[:start] + [s.rsplit(",", 1)[0] for s in lines[start:]]) + "\n"
    )
    assert read_grid(tmp_path / "nodir.csv", setup) == grid
    bad = lines[: start + 1] + [lines[start + 1].rsplit(",", 1)[0] + ",2"]
    (tmp_path / "bad.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(InputError, match="not a direction"):
        read_grid(tmp_path / "bad.csv", setup)


@pytest.mark.slow
def test_a_simulated_grid_recovers_every_encoder_term(tmp_path):
    """Fitted with every term free: each within 4 standard errors of the truth."""
    setup, grid = _grid(tmp_path)
    read = read_grid(write_grid(tmp_path / "grid.csv", grid, setup=setup), setup)
    result = ij.fit(ij.build_problem(read, model="kinematic", setup=setup, free=list(TRUTH)))
    assert result.converged
    for name, value, err in zip(result.names, result.value, result.stderr, strict=True):
        assert abs(value - TRUTH[name]) < 4 * err, (name, value, TRUTH[name], err)
