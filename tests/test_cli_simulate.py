"""``isp-jax simulate`` end to end, in process."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from isp_jax.cli import main
from isp_jax.data import example_grid_path, read_grid
from isp_jax.simulate import simulate_grid


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_ideal_paper_grid_by_default(tmp_path, capsys):
    out = tmp_path / "ideal.csv"
    assert main(["simulate", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    grid = read_grid(out)
    assert grid.n_poses == 63
    ideal = simulate_grid()
    np.testing.assert_array_equal(grid.readout_az, ideal.readout_az)
    np.testing.assert_array_equal(grid.readout_el, ideal.readout_el)
    assert grid.comments == (*ideal.comments, "simulated: grid=paper")
    assert "SIMULATED" in grid.comments[0]


def test_options_reach_the_simulation(tmp_path):
    truth = {"platform_el_tilt_y": 90.0, "mount_y": -20.0}
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    out = tmp_path / "sim.csv"
    argv = ["simulate", "--out", str(out), "--truth", str(tmp_path / "truth.json"),
            "--noise-arcsec", "1.5", "--seed", "4", "--grid=-10:10:5,-10:0:5"]  # fmt: skip
    assert main(argv) == 0
    grid = read_grid(out)
    assert grid.n_poses == 5 * 3
    from isp_jax.data import parse_grid_spec

    expected = simulate_grid(
        truth_arcsec=truth, noise_arcsec=1.5, seed=4, poses=parse_grid_spec("-10:10:5,-10:0:5")
    )
    np.testing.assert_array_equal(grid.readout_az, expected.readout_az)
    np.testing.assert_array_equal(grid.readout_el, expected.readout_el)
    text = out.read_text()
    assert '"platform_el_tilt_y": 90.0' in text and "noise_arcsec=1.5" in text and "seed=4" in text


def test_reproduces_the_embedded_example_from_its_truth_file(tmp_path):
    truth_file = example_grid_path().with_name("paper_grid_truth.json")
    truth = json.loads(truth_file.read_text())
    out = tmp_path / "again.csv"
    argv = ["simulate", "--out", str(out), "--truth", str(truth_file),
            "--noise-arcsec", str(truth["noise_arcsec"]), "--seed", str(truth["seed"])]  # fmt: skip
    assert main(argv) == 0
    again, shipped = read_grid(out), read_grid(example_grid_path())
    np.testing.assert_array_equal(again.commands["turntable_az"], shipped.commands["turntable_az"])
    np.testing.assert_allclose(again.readout_az, shipped.readout_az, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("truth_text", "extra", "needle"),
    [
        (None, ["--truth", "missing.json"], "no such file"),
        ("{not json", [], "not valid JSON"),
        ('["mount_x"]', [], "JSON object"),
        ('{"mount_x": "big"}', [], "finite number"),
        ('{"wobble": 1}', [], "unknown error terms"),
        (None, ["--grid", "1:2"], "grid spec"),
        (None, ["--noise-arcsec", "-3"], "--noise-arcsec"),
        (None, ["--setup", "gimbal9"], "unknown setup 'gimbal9'"),
        (None, ["--out", "."], "this is a folder"),
    ],
)
def test_bad_input_exit_2_one_line_no_file(
    tmp_path, capsys, monkeypatch, truth_text, extra, needle
):
    monkeypatch.chdir(tmp_path)
    argv = ["simulate", "--out", "out.csv", *extra]
    if truth_text is not None:
        (tmp_path / "truth.json").write_text(truth_text)
        argv += ["--truth", "truth.json"]
    assert main(argv) == 2
    assert needle in _one_error_line(capsys)
    assert not (tmp_path / "out.csv").exists()


def test_help_states_units(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["simulate", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for needle in ("--noise-arcsec", "arcsec", "--truth", "--seed", "--grid", "deg", "--setup"):
        assert needle in text


# ------------------------------------------- simulate writes only grids that fit accepts


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (
            ["--setup", "YAW_PITCH", "--grid=-4:4:1,-70:70:10"],
            "outside its joint's range [-60, 60]",
        ),
        (["--setup", "YAW_PITCH", "--grid=-10:10:1,-4:4:1"], "outside the autocollimator's field"),
        (["--grid=-90:90:10,-20:10:5"], "outside the autocollimator's field"),
        (["--noise-arcsec", "30000"], "outside the autocollimator's field"),
        (["--truth", "BIG"], "is not an error term of a gimbal"),
        (["--truth", "FIELD"], "outside the autocollimator's field"),
    ],
)
def test_a_grid_fit_would_refuse_is_not_written(tmp_path, capsys, request, argv, needle):
    (tmp_path / "big.json").write_text('{"ac_zero_az": 1e9}')
    (tmp_path / "field.json").write_text('{"ac_zero_el": 20000}')  # 5.6 deg, a valid term
    setup = str(request.path.parent / "data" / "yaw_pitch.toml")
    names = {"YAW_PITCH": setup, "BIG": str(tmp_path / "big.json"),
             "FIELD": str(tmp_path / "field.json")}  # fmt: skip
    out = tmp_path / "out.csv"
    assert main(["simulate", "--grid=-10:10:10,-10:0:10", "--out", str(out)]) == 0
    capsys.readouterr()
    before = out.read_text()  # a previous result of simulate's own
    assert main(["simulate", "--out", str(out), *[names.get(a, a) for a in argv]]) == 2
    assert needle in _one_error_line(capsys)
    assert out.read_text() == before  # neither replaced nor removed


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    first=st.tuples(st.integers(-40, 40), st.integers(0, 12)),
    second=st.tuples(st.integers(-95, 90), st.integers(0, 12)),
    truth=st.dictionaries(
        st.sampled_from(["ac_zero_az", "ac_zero_el", "platform_el_tilt_y", "mount_z"]),
        st.floats(-40000, 40000, allow_nan=False),
        max_size=2,
    ),
    noise=st.sampled_from([0.0, 2.0, 3e4]),
)
def test_what_simulate_writes_fit_reads(tmp_path, first, second, truth, noise):
    from isp_jax.errors import InputError

    (lo1, n1), (lo2, n2) = first, second
    spec = f"{lo1}:{lo1 + 2 * n1}:2,{lo2}:{lo2 + 2 * n2}:2"
    out = tmp_path / f"g{abs(hash((spec, str(truth), noise)))}.csv"
    (tmp_path / "t.json").write_text(json.dumps(truth))
    argv = ["simulate", "--out", str(out), f"--grid={spec}", "--truth", str(tmp_path / "t.json"),
            "--noise-arcsec", str(noise)]  # fmt: skip
    code = main(argv)
    assert code in (0, 2)
    if code == 0:
        grid = read_grid(out)  # raises InputError if fit could not read it
        assert grid.n_poses == (n1 + 1) * (n2 + 1)
    else:
        assert not out.exists()
        with pytest.raises(InputError):
            from isp_jax.data import parse_grid_spec

            simulate_grid(truth_arcsec=truth, noise_arcsec=noise, poses=parse_grid_spec(spec))


def test_simulate_reads_the_poses_of_a_design_csv(tmp_path):
    """``--grid design.csv``: the rows of a plan (its envelope columns, empty readouts and
    the ``order`` column) in their order, simulated as a grid spec of the same poses is."""
    plan = tmp_path / "design.csv"
    plan.write_text("# a plan\nturntable_az_deg,turntable_el_deg,readout_az_arcsec,"
                    "readout_el_arcsec,order\n10,-5,,,1\n-15,0,,,2\n0,5,,,3\n")  # fmt: skip
    out = tmp_path / "sim.csv"
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"ac_zero_az": -300.0}))
    assert main(["simulate", "--grid", str(plan), "--truth", str(truth), "--out", str(out)]) == 0
    grid = read_grid(out)
    np.testing.assert_allclose(np.degrees(grid.commands["turntable_az"]), [10, -15, 0])
    np.testing.assert_allclose(np.degrees(grid.commands["platform_el"]), [5, 0, -5])
    poses = (np.radians([10.0, -15.0, 0.0]), np.radians([-5.0, 0.0, 5.0]))
    expected = simulate_grid(truth_arcsec={"ac_zero_az": -300.0}, poses=poses)
    np.testing.assert_allclose(grid.readout_az, expected.readout_az, atol=1e-12)


def test_simulate_refuses_a_table_without_the_envelope_columns(tmp_path, capsys):
    plan = tmp_path / "poses.csv"
    plan.write_text("turntable_az_deg,readout_az_arcsec\n10,\n")
    assert main(["simulate", "--grid", str(plan), "--out", str(tmp_path / "s.csv")]) == 2
    assert "turntable_el_deg" in capsys.readouterr().err
    assert not (tmp_path / "s.csv").exists()
