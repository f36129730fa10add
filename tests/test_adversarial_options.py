"""Adversarial: ambiguous options refused, inputs that broke readers, Python misuses, and
messages that say what is wrong (issue 32).

Families: ambiguous options (a ``--fix`` name twice, a truth naming a term the model does
not have, ``--truth`` where it cannot apply, a ``--given`` file of another kind than the
design); inputs (a pipe or a file name that is not UTF-8, a ``.mod`` without its caption
or with a sigma beyond an angle, fullwidth digits, a readout of 1e-320, a TPOINT run
without caption or option lines, a pose outside its joint's range for ``predict``);
library misuses, each an :class:`~isp_jax.errors.InputError` naming the argument;
misleading messages (options that do not exist, reasons said under ``--quiet``).
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import pytest
from helpers import refused_in_one_line as _one_line
from helpers import run_cli as _run

import isp_jax
from isp_jax import build_problem, calibrate, fit, sample, simulate_grid
from isp_jax.apply.model import load_model
from isp_jax.data import parse_grid_spec, read_grid, sniff_format
from isp_jax.errors import InputError
from isp_jax.io.modfile import read_mod
from isp_jax.io.tpoint_file import read_tpoint

DATA = Path(__file__).parent / "data"
RUN = DATA / "auxtel_20200125.dat"
HEADER = "turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec"


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


@pytest.fixture
def grid_file(tmp_path) -> Path:
    path = tmp_path / "g.csv"
    from isp_jax.cli import main

    code = main(["simulate", "--grid=-20:20:10,-20:10:10", "--noise-arcsec", "1",
                             "--out", str(path), "--quiet"])  # fmt: skip
    assert code == 0
    return path


# ---------------------------------------------------------------- ambiguous options


def _truth(tmp_path, obj) -> Path:
    path = tmp_path / "truth.json"
    path.write_text(json.dumps(obj))
    return path


AMBIGUOUS = {
    "--fix a name twice": (lambda t, g: ["fit", g, "--fix", "ac_zero_az=1,ac_zero_az=2"],
                           "given twice"),
    "--fix a name twice, spaced": (lambda t, g: ["fit", g, "--fix", "mount_x=1, mount_x =1"],
                                   "given twice"),
    "--truth of an unknown term": pytest.param(
        lambda t, g: ["fit", g, "--free", "ac_zero_az", "--truth", _truth(t, {"wobble": 3.0})],
        "wobble", marks=pytest.mark.slow),
    "--truth for several nights": (lambda t, g: ["fit", RUN, DATA / "auxtel_20200219.dat",
                                                 "--terms", "IA,IE", "--truth",
                                                 _truth(t, {"IA": 1.0})], "--truth"),
    "--given a run for the paper setup": (lambda t, g: ["design", "--n-poses", "8", "--given",
                                                        RUN], "pointing run"),
    "--given a grid for a TPOINT design": (lambda t, g: ["design", "--model", "tpoint",
                                                         "--free", "IA,IE", "--n-poses", "8",
                                                         "--given", g], "grid of poses"),
}  # fmt: skip


@pytest.mark.parametrize(
    "argv, needle",
    [c if isinstance(c, tuple) else c for c in AMBIGUOUS.values()],
    ids=AMBIGUOUS.keys(),
)
def test_an_ambiguous_option_is_refused_in_one_line(tmp_path, capsys, grid_file, argv, needle):
    out = tmp_path / "o"
    code, err, _ = _run([*argv(tmp_path, grid_file), "--out", out], capsys)
    _one_line(code, err, needle)
    assert not out.exists()


TRUTHS = {
    "an unknown term": {"wobble": 3.0},
    "another kind's term": {"IA": 3.0},
    "one known, one not": {"ac_zero_az": 1.0, "ac_zero_elevation": 2.0},
}


@pytest.mark.slow  # the fit runs first: a --terms auto selection decides the model's terms
@pytest.mark.parametrize("truth", TRUTHS.values(), ids=TRUTHS.keys())
def test_a_truth_naming_a_term_the_model_lacks_is_refused(small, truth):
    grid, _ = small
    with pytest.raises(InputError, match="truth") as info:
        calibrate(grid, free=("ac_zero_az", "ac_zero_el"), truth=truth)
    assert all(n in str(info.value) for n in truth if n not in ("ac_zero_az",))


@pytest.mark.slow
def test_a_truth_of_held_terms_is_still_accepted(tmp_path, capsys, grid_file):
    """The simulation's truth names every term; the fit frees two: the rest are held."""
    truth = _truth(tmp_path, {"ac_zero_az": 0.0, "platform_el_tilt_y": 0.0})
    code, err, _ = _run(["fit", grid_file, "--free", "ac_zero_az,ac_zero_el", "--truth", truth,
                         "--out", tmp_path / "o", "--quiet"], capsys)  # fmt: skip
    assert code in (0, 3), err


# ---------------------------------------------------------------- inputs that broke readers


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
@pytest.mark.parametrize("command", ["fit", "sample", "apply", "compare"])
def test_a_pipe_given_as_the_input_is_refused_not_waited_on(tmp_path, capsys, command):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    argv = {"fit": ["fit", fifo, "--out", tmp_path / "o"],
            "sample": ["sample", fifo, "--out", tmp_path / "o"],
            "apply": ["apply", fifo, fifo, "--out", tmp_path / "o"],
            "compare": ["compare", fifo, fifo]}[command]  # fmt: skip
    code, err, _ = _run(argv, capsys)
    _one_line(code, err, "not a regular file")


@pytest.mark.parametrize("where", ["input", "out"])
def test_a_file_name_that_is_not_utf8_is_refused_in_one_line(tmp_path, capsys, grid_file, where):
    odd = os.fsdecode(os.fsencode(str(tmp_path)) + b"/bad\xff.csv")
    if where == "input":
        Path(odd).write_bytes(grid_file.read_bytes())
        argv = ["fit", odd, "--out", tmp_path / "o"]
    else:
        argv = ["simulate", "--grid=-10:10:10,-10:0:10", "--out", odd]
    code, err, _ = _run(argv, capsys)
    _one_line(code, err, "not valid UTF-8", "\\xff")


MODS = {
    "no caption: a T record first": ("T 80 0.93 0.98\n IA 12.0 0.9\n IE -3.0 0.5\nEND\n",
                                     "no caption"),
    "no caption: a term first": (" IA 12.0 0.9\n IE -3.0 0.5\nEND\n", "no caption"),
    "a sigma of 1e300": ("m\nT 80 0.93 0.98\n IA 12.0 1e300\n IE -3.0 0.5\nEND\n", "sigma"),
    "a fullwidth value": ("m\nT 80 0.93 0.98\n IA １２ 0.9\n IE -3.0 0.5\nEND\n", "not a number"),
}  # fmt: skip


@pytest.mark.parametrize("text, needle", MODS.values(), ids=MODS.keys())
def test_a_broken_mod_file_is_refused_by_the_reader_and_compare(tmp_path, capsys, text, needle):
    path = tmp_path / "m.mod"
    path.write_text(text)
    with pytest.raises(InputError, match=needle):
        read_mod(path)
    good = tmp_path / "a.mod"
    good.write_text("a\nT 80 0.93 0.98\n IA 12.0 0.9\n IE -3.0 0.5\nEND\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning from a NaN let through
        code, err, _ = _run(["compare", good, path], capsys)
    _one_line(code, err, needle)


def test_a_caption_that_reads_like_words_is_still_a_caption(tmp_path):
    path = tmp_path / "m.mod"
    path.write_text("MMT 2021 night\nT 80 0.93 0.98\n IA 12.0 0.9\nEND\n")
    assert read_mod(path).names == ("IA",) and read_mod(path).caption == "MMT 2021 night"


GRID_CELLS = {
    "fullwidth digits": ("１２", False),
    "arabic-indic digits": ("\u0661\u0662", False),
    "a readout of 1e-320": ("1e-320", True),
    "a readout of 1e-5000": ("1e-5000", True),
}


@pytest.mark.parametrize("cell, ok", GRID_CELLS.values(), ids=GRID_CELLS.keys())
def test_a_grid_cell_is_a_number_only_in_ascii_and_any_small_one_is(tmp_path, cell, ok):
    path = tmp_path / "g.csv"
    path.write_text(f"{HEADER}\n0,0,{cell},1\n10,0,2,1\n")
    if ok:
        assert abs(read_grid(path).readout_az[0]) < 1e-300
    else:
        with pytest.raises(InputError, match="not a number"):
            read_grid(path)


def test_a_fullwidth_number_in_a_tpoint_run_is_refused(tmp_path):
    lines = RUN.read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line[:1].isdigit() and len(line.split()) >= 4)
    lines[i] = lines[i].replace("0", "０", 1)
    path = tmp_path / "r.dat"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="not a number"):
        read_tpoint(path)


def _stripped_run(tmp_path, keep_caption: bool) -> Path:
    lines = [line for line in RUN.read_text().splitlines() if not line.startswith((":", "!"))]
    path = tmp_path / "bare.dat"
    path.write_text("\n".join(lines if keep_caption else lines[1:]) + "\n")
    return path


@pytest.mark.parametrize("keep_caption", [True, False], ids=["no options", "no caption"])
def test_a_tpoint_run_without_its_option_lines_is_not_diagnosed_as_a_grid(tmp_path, capsys,
                                                                         keep_caption):  # fmt: skip
    path = _stripped_run(tmp_path, keep_caption)
    assert sniff_format(path.read_text()) == "tpoint"
    code, err, _ = _run(["fit", path, "--out", tmp_path / "o"], capsys)
    _one_line(code, err, "ALTAZ" if keep_caption else "caption")
    assert "header" not in err.lower()  # not a CSV complaint


def test_the_real_grids_and_runs_keep_their_formats():
    assert all(sniff_format(p.read_text(errors="replace")) in ("tpoint", "mmtlog")
               for p in DATA.glob("*.dat"))  # fmt: skip
    example = Path(isp_jax.__file__).parent / "examples" / "paper_grid_simulated.csv"
    assert sniff_format(example.read_text()) == "grid"


POSES = {
    "a grid spec beyond 90 deg": ["--grid=0:10:5,80:100:10"],
    "a table beyond 90 deg": ["--grid", "TABLE"],
}


@pytest.mark.parametrize("extra", POSES.values(), ids=POSES.keys())
def test_predict_refuses_an_elevation_the_readers_refuse(tmp_path, capsys, extra):
    model = tmp_path / "m.mod"
    model.write_text("a\nT 80 0.93 0.98\n IA 12.0 0.9\n IE -3.0 0.5\nEND\n")
    table = tmp_path / "poses.csv"
    table.write_text("az_deg,el_deg\n10,45\n10,100\n")
    extra = [str(table) if e == "TABLE" else e for e in extra]
    code, err, _ = _run(["predict", model, *extra, "--out", tmp_path / "p.csv"], capsys)
    _one_line(code, err, "90")
    assert not (tmp_path / "p.csv").exists()


# ---------------------------------------------------------------- library misuses


@pytest.fixture(scope="module")
def small():
    grid = simulate_grid(poses=parse_grid_spec("-10:10:10,-10:0:10"), noise_arcsec=1.0)
    return grid, build_problem(grid, free=("ac_zero_az", "ac_zero_el"))


MISUSES = {
    "read_grid(123)": (lambda g, p: read_grid(123), "path"),
    "read_grid(None)": (lambda g, p: read_grid(None), "path"),
    "load_model(123)": (lambda g, p: load_model(123), "path"),
    "calibrate(123)": (lambda g, p: calibrate(123), "source"),
    "calibrate(out=5)": (lambda g, p: calibrate(g, out=5), "out"),
    "calibrate(harmonic_order=100)": (lambda g, p: calibrate(RUN, terms="auto",
                                                             harmonic_order=100),
                                      "harmonic_order"),
    "calibrate(harmonic_order=2.5)": (lambda g, p: calibrate(RUN, harmonic_order=2.5),
                                      "harmonic_order"),
    "calibrate(mask=[5.5])": (lambda g, p: calibrate(RUN, mask=[5.5]), "mask"),
    "calibrate(mask=[0])": (lambda g, p: calibrate(RUN, mask=[0]), "mask"),
    "calibrate(mask=5)": (lambda g, p: calibrate(RUN, mask=5), "mask"),
    "calibrate(sigma_arcsec='2')": (lambda g, p: calibrate(g, sigma_arcsec="2"),
                                    "sigma_arcsec"),
    "calibrate(sigma_arcsec=nan)": (lambda g, p: calibrate(g, sigma_arcsec=float("nan")),
                                    "sigma_arcsec"),
    "calibrate(free=[])": (lambda g, p: calibrate(g, free=[]), "free"),
    "calibrate(require_arcsec='60')": (lambda g, p: calibrate(g, require_arcsec="60"),
                                       "require_arcsec"),
    "calibrate(max_steps=10**12)": (lambda g, p: calibrate(g, max_steps=10**12), "max_steps"),
    "calibrate(max_steps=1.5)": (lambda g, p: calibrate(g, max_steps=1.5), "max_steps"),
    "fit(require_arcsec='60')": (lambda g, p: fit(p, require_arcsec="60"), "require_arcsec"),
    "fit(rtol=nan)": (lambda g, p: fit(p, rtol=float("nan")), "rtol"),
    "fit(rtol=-1)": (lambda g, p: fit(p, rtol=-1), "rtol"),
    "fit(rtol='1e-8')": (lambda g, p: fit(p, rtol="1e-8"), "rtol"),
    "fit(atol=nan)": (lambda g, p: fit(p, atol=float("nan")), "atol"),
    "fit(max_steps=10**12)": (lambda g, p: fit(p, max_steps=10**12), "max_steps"),
    "fit(max_steps=True)": (lambda g, p: fit(p, max_steps=True), "max_steps"),
    "fit(robust_scale=-1)": (lambda g, p: fit(p, robust="huber", robust_scale=-1.0),
                             "robust_scale"),
    "sample(priors=[1])": (lambda g, p: sample(p, priors=[1], steps=10), "priors"),
    "sample(priors='normal')": (lambda g, p: sample(p, priors="normal", steps=10), "priors"),
    "build_problem(fixed={'a': '1'})": (lambda g, p: build_problem(
        g, fixed={"ac_zero_az": "1"}), "fixed"),
    "build_problem(sigma_arcsec='2')": (lambda g, p: build_problem(g, sigma_arcsec="2"),
                                        "sigma_arcsec"),
    "build_problem(sigma_arcsec={'az': '2'})": (lambda g, p: build_problem(
        g, sigma_arcsec={"az": "2"}), "sigma_arcsec"),
    "simulate_grid(truth_arcsec=[1])": (lambda g, p: simulate_grid(truth_arcsec=[1]),
                                        "truth_arcsec"),
    "simulate_grid(truth_arcsec='x')": (lambda g, p: simulate_grid(truth_arcsec="x"),
                                        "truth_arcsec"),
    "parse_grid_spec(5)": (lambda g, p: parse_grid_spec(5), "spec"),
    "refit without from_model": (lambda g, p: calibrate(RUN, refit="IA"), "from_model (--from)"),
    "calibrate(reject=-1)": (lambda g, p: calibrate(RUN, reject=-1), "reject"),
}  # fmt: skip


@pytest.mark.parametrize("call, name", MISUSES.values(), ids=MISUSES.keys())
def test_a_library_misuse_is_an_input_error_naming_the_argument(small, call, name):
    grid, problem = small
    with pytest.raises(InputError) as info:
        call(grid, problem)
    assert name in str(info.value), str(info.value)
    assert "--from-model" not in str(info.value)


# ---------------------------------------------------------------- messages


@pytest.mark.slow
def test_the_reasons_of_not_trusted_are_said_under_quiet(tmp_path, capsys, grid_file):
    code, err, out = _run(["fit", grid_file, "--require-arcsec", "1e-6", "--quiet",
                           "--out", tmp_path / "o"], capsys)  # fmt: skip
    assert code == 3 and out == ""
    assert "NOT TRUSTED" in err and "reason(s) above" not in err
    assert "not determined" in err or "standard error" in err, err


def test_a_step_limit_message_names_the_option_that_exists():
    import optimistix as optx

    from isp_jax.fitting.engine import result_message

    text = result_message(optx.RESULTS.nonlinear_max_steps_reached)
    assert "--max-steps" in text and "`max_steps`" not in text


def test_a_refused_fix_from_the_library_names_no_option_that_does_not_exist(small):
    grid, _ = small
    with pytest.raises(InputError) as info:
        calibrate(grid, prior_from_model=True)
    assert "(--from)" in str(info.value) and "--from-model)" not in str(info.value)
