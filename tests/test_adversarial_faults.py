"""Adversarial: no traceback from the command line, an InputError naming the argument
from Python, and messages that say what is wrong (issue 21).

Families: a CSV cell beyond the csv module's field limit; a corrupt chain checkpoint;
a TPOINT design with few poses; library calls with mismatched lengths, wrong types or
NaN commands; ``build_problem(run, setup=...)`` with a setup that does not apply;
misleading messages (all readouts empty, a stray ``!`` line in a CSV). The checkpoint
and design cases through the command line run the sampler or the design: slow tier.
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from helpers import refused_in_one_line as _one_line
from helpers import run_cli as _run

from isp_jax import build_problem, simulate_grid
from isp_jax.apply.model import CalibrationModel
from isp_jax.bayes.emcee_driver import load_checkpoint
from isp_jax.data import Grid, parse_grid_spec, read_grid, sniff_format
from isp_jax.errors import InputError
from isp_jax.io import PointingRun

HEADER = "turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec"


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


# ---------------------------------------------------------------- files that break readers

LONG_CELLS = {
    "readout cell": f"{HEADER}\n0,0,{'1' * 131_073},1\n10,0,1,1\n",
    "quoted cell": f'{HEADER}\n0,0,"{"9" * 200_000}",1\n10,0,1,1\n',
    "header cell": f"{HEADER},{'x' * 131_073}\n0,0,1,1\n",
}


@pytest.mark.parametrize("text", LONG_CELLS.values(), ids=LONG_CELLS.keys())
def test_a_cell_beyond_the_csv_field_limit_exits_2_naming_the_line(tmp_path, capsys, text):
    path = tmp_path / "g.csv"
    path.write_text(text)
    code, err, _ = _run(["fit", path, "--out", tmp_path / "o"], capsys)
    _one_line(code, err, "line ")
    assert not (tmp_path / "o").exists()


def _zip_bytes(arrays: dict) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


_GOOD = {"chain": np.zeros((2, 4, 3)), "log_prob": np.zeros((2, 4)), "accepted": np.zeros(4),
         "rng_keys": np.zeros(624, np.uint32), "rng_pos": np.int64(0),
         "rng_has_gauss": np.int64(0), "rng_cached": np.float64(0),
         "meta": np.array(json.dumps({"names": ["a"]}))}  # fmt: skip
CHECKPOINTS = {
    "random bytes": b"\x13\x37" * 500,
    "empty": b"",
    "truncated zip": _zip_bytes(_GOOD)[:300],
    "a zip of something else": b"",  # filled below
    "no meta": _zip_bytes({k: v for k, v in _GOOD.items() if k != "meta"}),
    "meta not JSON": _zip_bytes(_GOOD | {"meta": np.array("{not json")}),
    "meta a list": _zip_bytes(_GOOD | {"meta": np.array("[1, 2]")}),
    "rng_pos a string": _zip_bytes(_GOOD | {"rng_pos": np.array("x")}),
}
_other = io.BytesIO()
with zipfile.ZipFile(_other, "w") as _z:
    _z.writestr("readme.txt", "not a chain")
CHECKPOINTS["a zip of something else"] = _other.getvalue()


@pytest.mark.parametrize("content", CHECKPOINTS.values(), ids=CHECKPOINTS.keys())
def test_a_corrupt_checkpoint_is_an_input_error(tmp_path, content):
    path = tmp_path / "o.chain-checkpoint.npz"
    path.write_bytes(content)
    with pytest.raises(InputError, match="cannot read the chain checkpoint"):
        load_checkpoint(path)


def test_a_whole_checkpoint_still_loads(tmp_path):
    path = tmp_path / "c.npz"
    path.write_bytes(_zip_bytes(_GOOD))
    saved = load_checkpoint(path)
    assert saved["meta"] == {"names": ["a"]} and saved["rng_state"][0] == "MT19937"


@pytest.mark.slow
@pytest.mark.parametrize("content", ["random bytes", "truncated zip", "meta not JSON"])
def test_resume_from_a_corrupt_checkpoint_exits_2(tmp_path, capsys, content):
    grid = tmp_path / "g.csv"
    from isp_jax.data import write_grid

    write_grid(grid, simulate_grid(poses=parse_grid_spec("-10:10:10,-10:0:10"), noise_arcsec=1,
                                   truth_arcsec={"ac_zero_az": 20.0}))  # fmt: skip
    (tmp_path / "o.chain-checkpoint.npz").write_bytes(CHECKPOINTS[content])
    argv = ["sample", grid, "--free", "ac_zero_az,ac_zero_el", "--steps", "200", "--burn", "50",
            "--resume", "--no-progress", "--out", tmp_path / "o"]  # fmt: skip
    code, err, _ = _run(argv, capsys)
    _one_line(code, err, "checkpoint")
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
@pytest.mark.parametrize("n_poses", [5, 9])
def test_a_tpoint_design_with_few_poses_has_no_traceback(tmp_path, capsys, n_poses):
    out = tmp_path / "d"
    argv = ["design", "--model", "tpoint", "--n-poses", n_poses, "--restarts", "1", "--out", out]
    code, err, _ = _run(argv, capsys)
    assert code in (0, 2, 3) and "Traceback" not in err, err
    if code == 0:
        assert (out / "design.csv").is_file()


# ---------------------------------------------------------------- library misuse


@pytest.fixture(scope="module")
def small():
    grid = simulate_grid(poses=parse_grid_spec("-10:10:10,-10:0:10"))
    problem = build_problem(grid, free=("ac_zero_az", "ac_zero_el"))
    model = CalibrationModel.from_problem(problem, np.array([5.0, -3.0]), covariance=np.eye(2))
    return grid, model


def _misuse(small):
    grid, model = small
    zeros = np.zeros
    return {
        "Grid.from_poses lengths": (lambda: Grid.from_poses("paper", zeros(3), zeros(4)),
                                    "first and second"),
        "Grid.from_poses strings": (lambda: Grid.from_poses("paper", ["a"], [0.0]), "first"),
        "build_problem free an int": (lambda: build_problem(grid, free=5), "free"),
        "build_problem free of ints": (lambda: build_problem(grid, free=[1, 2]), "free"),
        "build_problem fixed a list": (lambda: build_problem(grid, fixed=[1, 2]), "fixed"),
        "build_problem fixed 1e300": (lambda: build_problem(grid, fixed={"mount_x": 1e300}),
                                      "mount_x"),
        "build_problem sigma a word": (lambda: build_problem(grid, sigma_arcsec="x"), "sigma"),
        "build_problem sigma nan": (lambda: build_problem(grid, sigma_arcsec=np.nan), "sigma"),
        "build_problem a path": (lambda: build_problem("g.csv"), "source"),
        "predict NaN command": (lambda: model.predict({"turntable_az": [np.nan],
                                                       "turntable_el": [0.0]}), "NaN"),
        "predict lengths": (lambda: model.predict({"turntable_az": zeros(3),
                                                   "turntable_el": zeros(4)}), "shapes"),
        "predict a list": (lambda: model.predict([1.0, 2.0]), "commands"),
        "predict strings": (lambda: model.predict({"turntable_az": ["a"],
                                                   "turntable_el": [0.0]}), "turntable_az"),
        "predict unknown command": (lambda: model.predict({"yaw": [0.0]}), "unknown commands"),
        "correct lengths": (lambda: model.correct(zeros(3), zeros(4)), "broadcast"),
        "correct given a list": (lambda: model.correct(zeros(1), zeros(1), [1.0]), "given"),
        "simulate poses lengths": (lambda: simulate_grid(poses=(zeros(3), zeros(4))), "poses"),
        "simulate truth nan": (lambda: simulate_grid(truth_arcsec={"ac_zero_az": np.nan}),
                               "ac_zero_az"),
    }  # fmt: skip


MISUSE_IDS = list(_misuse((None, None)).keys())


@pytest.mark.parametrize("case", MISUSE_IDS)
def test_library_misuse_is_an_input_error_naming_the_argument(small, case):
    call, needle = _misuse(small)[case]
    with pytest.raises(InputError) as info:
        call()
    assert needle.lower() in str(info.value).lower(), str(info.value)


def _run_of(n=12):
    el = np.deg2rad(np.linspace(20, 80, n))
    az = np.deg2rad(np.linspace(0, 330, n))
    return PointingRun(obs_az=az, obs_el=el, raw_az=az, raw_el=el, masked=np.zeros(n, bool))


@pytest.mark.parametrize("model", ["tpoint", "kinematic"])
@pytest.mark.parametrize("setup", ["elevation_outer", "equat", "my_gimbal.toml"])
def test_build_problem_of_a_run_does_not_ignore_its_setup(model, setup):
    with pytest.raises(InputError, match="setup"):
        build_problem(_run_of(), model=model, setup=setup)


@pytest.mark.parametrize("setup", ["paper", "altaz"])
def test_build_problem_of_a_run_accepts_its_own_mount(setup):
    assert build_problem(_run_of(), model="tpoint", setup=setup, free=["IA", "IE"]).names == (
        "IA",
        "IE",
    )


# ---------------------------------------------------------------- messages that mislead


def test_all_readouts_empty_says_nothing_was_measured(tmp_path, capsys):
    path = tmp_path / "g.csv"
    path.write_text(f"{HEADER}\n0,0,,\n10,0,,\n0,10,,\n10,10,,\n")
    code, err, _ = _run(["fit", path, "--out", tmp_path / "o"], capsys)
    _one_line(code, err, "no readout was measured")
    assert "no free terms" not in err


STRAY_BANG = {
    "before the header": f"! a note\n{HEADER}\n0,0,1,1\n",
    "among the rows": f"{HEADER}\n0,0,1,1\n! a note\n10,0,1,1\n",
    "after comments": f"# grid\n# of a gimbal\n{HEADER}\n!\n0,0,1,1\n",
}


@pytest.mark.parametrize("text", STRAY_BANG.values(), ids=STRAY_BANG.keys())
def test_a_stray_bang_line_does_not_make_a_csv_a_tpoint_run(tmp_path, capsys, text):
    assert sniff_format(text) == "grid"
    path = tmp_path / "g.csv"
    path.write_text(text)
    code, err, _ = _run(["fit", path, "--out", tmp_path / "o"], capsys)
    assert code == 2 and "Traceback" not in err, err
    assert "TPOINT" not in err and "line" in err, err


def test_tpoint_runs_are_still_recognised():
    mmt = "! MMT data\n! more\nMMT 2021\n: ALTAZ\n31 41 19.6\n"
    auxtel = "LSST Auxiliary Telescope, 2020 Jan 26\n: ALTAZ\n: ROTNL\n-30 14 40.2\n"
    assert sniff_format(mmt) == "tpoint" and sniff_format(auxtel) == "tpoint"
    assert sniff_format("! only comments\n! here\n") == "tpoint"


def test_a_grid_with_empty_readouts_still_reads(tmp_path):
    path = tmp_path / "design.csv"
    path.write_text(f"{HEADER}\n0,0,,\n10,0,,\n")
    assert read_grid(path).n_used == 0  # a design ready to measure; fitting it is refused
