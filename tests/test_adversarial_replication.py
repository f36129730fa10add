"""Adversarial: replicated data is never trusted as independent (issue 32).

Families: the same night given twice to a many-night command (the same file, a copy, a
second link to it: ``fit A A``, ``validate A A B``, ``sample A A B``), refused with one
line; a pointing run with every star repeated and a grid whose rows are near-duplicates
(one pose read repeatedly, one row per reading), whose verdict says that the standard
errors assume independent readings (not trusted beyond ``REPLICA_FACTOR``); a few
repeats are a note; the real runs' own repeats (MMT 2025-03-26 reads seven stars twice in
a row) are counted against an independent count written here.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli as _run

from isp_jax import build_problem, fit, simulate_grid
from isp_jax.data import load_input, parse_grid_spec
from isp_jax.fitting.verdict import (
    REPLICA_FACTOR,
    REPLICA_TOL_ARCSEC,
    replication,
    run_replication,
)
from isp_jax.units import ARCSEC

DATA = Path(__file__).parent / "data"
A, B, C = (DATA / f"auxtel_{d}.dat" for d in ("20200125", "20200219", "20200314"))


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


# ---------------------------------------------------------------- the same night twice


def _twice(tmp_path, how) -> list:
    if how == "the same file":
        return [A, A, B]
    if how == "a copy":
        shutil.copy(A, tmp_path / "copy.dat")
        return [A, tmp_path / "copy.dat", B]
    if how == "a link":
        (tmp_path / "link.dat").symlink_to(A)
        return [A, B, tmp_path / "link.dat"]
    return [A, tmp_path / "sub" / ".." / A.name, B]  # "a path of its own"


HOW = ("the same file", "a copy", "a link", "another spelling")
COMMANDS = {
    "fit": lambda nights, out: ["fit", *nights, "--terms", "IA,IE", "--out", out],
    "sample": lambda nights, out: ["sample", *nights, "--terms", "IA,IE", "--steps", "50",
                                   "--out", out],
    "validate": lambda nights, out: ["validate", *nights, "--terms", "IA,IE", "--out",
                                     f"{out}.json"],
}  # fmt: skip


@pytest.mark.parametrize("how", HOW)
@pytest.mark.parametrize("command", COMMANDS)
def test_a_night_given_twice_is_refused(tmp_path, capsys, monkeypatch, command, how):
    if how == "another spelling":
        (tmp_path / "sub").mkdir()
        shutil.copy(A, tmp_path / A.name)
        monkeypatch.chdir(tmp_path)
    nights = _twice(tmp_path, how)
    out = tmp_path / "o"
    code, err, _ = _run(COMMANDS[command](nights, out), capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert "given twice" in err, err
    assert not out.exists() and not Path(f"{out}.json").exists()


# ---------------------------------------------------------------- replication counted


def _distinct_brute_force(poses: np.ndarray, tol: float) -> int:
    """Connected components of 'within tol in every coordinate', by a plain flood fill."""
    n, seen, groups = len(poses), np.zeros(len(poses), bool), 0
    for start in range(n):
        if seen[start]:
            continue
        groups += 1
        stack, seen[start] = [start], True
        while stack:
            i = stack.pop()
            near = np.flatnonzero(np.all(np.abs(poses - poses[i]) <= tol, axis=1) & ~seen)
            seen[near] = True
            stack.extend(near.tolist())
    return groups


def _grid_with_readings(repeats: np.ndarray, *, jitter_arcsec=0.3, seed=0):
    """The paper grid with pose k read ``repeats[k]`` times (commands jittered well within
    the tolerance, as a turntable's set points re-read), noise 1 arcsec."""
    rng = np.random.default_rng(seed)
    omega, alpha = parse_grid_spec("-20:20:5,-20:10:5")
    index = np.repeat(np.arange(omega.size), repeats)
    jitter = rng.uniform(-jitter_arcsec, jitter_arcsec, (2, index.size)) * ARCSEC
    poses = (omega[index] + jitter[0], alpha[index] + jitter[1])
    truth = {"ac_zero_az": 30.0, "ac_zero_el": -20.0, "platform_el_tilt_y": 25.0}
    return simulate_grid(poses=poses, truth_arcsec=truth, noise_arcsec=1.0, seed=seed)


@pytest.mark.parametrize("seed", range(4))
def test_replication_counts_as_an_independent_flood_fill(seed):
    rng = np.random.default_rng(seed)
    repeats = rng.integers(1, 4, 63)
    grid = _grid_with_readings(repeats, seed=seed)
    problem = build_problem(grid, free=("ac_zero_az", "ac_zero_el"))
    found = replication(problem)
    poses = np.stack([np.asarray(v) for v in problem.data["commands"].values()], 1) / ARCSEC
    assert found.n_readings == repeats.sum()
    assert found.n_distinct == _distinct_brute_force(poses, REPLICA_TOL_ARCSEC) == 63
    assert found.factor == pytest.approx(np.sqrt(repeats.sum() / 63))


@pytest.mark.slow
def test_a_grid_of_near_duplicate_rows_is_not_trusted():
    grid = _grid_with_readings(np.full(63, 3))
    result = fit(build_problem(grid, free=("ac_zero_az", "ac_zero_el", "platform_el_tilt_y")))
    verdict = result.verdict
    assert not verdict.trusted
    reason = next(r for r in verdict.reasons if "independent readings" in r)
    assert "126 of 189 readings" in reason and "1.73x" in reason


def test_a_few_repeats_are_a_note_not_a_reason():
    repeats = np.ones(63, int)
    repeats[:3] = 2  # factor sqrt(66 / 63) = 1.02
    result = fit(build_problem(_grid_with_readings(repeats), free=("ac_zero_az", "ac_zero_el")))
    assert result.verdict.trusted, result.verdict.reasons
    assert any("3 of 66 readings" in n for n in result.verdict.notes)


def test_poses_a_little_beyond_the_tolerance_are_distinct():
    grid = _grid_with_readings(np.full(63, 2), jitter_arcsec=0.0)
    omega = np.asarray(grid.commands["turntable_az"]).copy()
    omega[1::2] += 3 * REPLICA_TOL_ARCSEC * ARCSEC  # each second reading 3 arcsec away
    grid = dataclasses.replace(grid, commands={**grid.commands, "turntable_az": omega})
    assert replication(build_problem(grid, free=("ac_zero_az",))) is None


def _repeat_stars(tmp_path, times: int) -> Path:
    """auxtel_20200125.dat with each observation line written ``times`` times."""
    lines = A.read_text().splitlines()
    out = []
    for line in lines:
        words = line.split()
        star = len(words) >= 4 and not line.startswith(("!", ":")) and \
            all(w.replace(".", "").replace("-", "").isdigit() for w in words[:4])  # fmt: skip
        out += [line] * (times if star else 1)
    path = tmp_path / "repeated.dat"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.slow
def test_a_run_with_every_star_repeated_three_times_is_not_trusted(tmp_path, capsys):
    path = _repeat_stars(tmp_path, 3)
    run = load_input(path)
    assert run.n_obs == 3 * load_input(A).n_obs
    code, err, _ = _run(["fit", path, "--terms", "IA,IE,CA", "--out", tmp_path / "o"], capsys)
    assert code == 3, err
    assert "independent readings" in err and "1.73x" in err, err
    assert (tmp_path / "o" / "fit.json").is_file()  # written, with the reason


REAL_RUNS = sorted(DATA.glob("*.dat"))


@pytest.mark.parametrize("path", REAL_RUNS, ids=[p.stem for p in REAL_RUNS])
def test_the_real_runs_repeats_match_an_independent_count(path):
    run = load_input(path)
    problem = build_problem(run, model="tpoint", free=("IA", "IE"))
    used = ~np.asarray(run.masked)
    el, rel = np.asarray(run.obs_el)[used], np.asarray(run.raw_el)[used]
    poses = np.stack([np.asarray(run.obs_az)[used] * np.cos(el), el,
                      np.asarray(run.raw_az)[used] * np.cos(rel), rel], 1) / ARCSEC  # fmt: skip
    distinct = _distinct_brute_force(poses, REPLICA_TOL_ARCSEC)
    found = replication(problem)
    assert (found is None) == (distinct == len(poses))
    if found is not None:
        assert (found.n_readings, found.n_distinct) == (len(poses), distinct)
        assert found.factor < REPLICA_FACTOR  # the real runs' repeats are a note


@pytest.mark.parametrize("path", REAL_RUNS, ids=[p.stem for p in REAL_RUNS])
def test_a_runs_own_replication_is_its_problems(path):
    """The many-night fits count a night's repeats from its run: the same count."""
    run = load_input(path)
    by_run = run_replication(run)
    by_problem = replication(build_problem(run, model="tpoint", free=("IA", "IE")))
    assert (by_run is None) == (by_problem is None)
    if by_run is not None:
        assert (by_run.n_readings, by_run.n_distinct) == (
            by_problem.n_readings,
            by_problem.n_distinct,
        )


def test_a_pooled_fit_of_a_night_with_every_star_repeated_is_not_trusted(tmp_path):
    from isp_jax.selection.nights import fit_pooled, pooled_json

    repeated = load_input(_repeat_stars(tmp_path, 3))
    other = load_input(DATA / "auxtel_20200219.dat")
    runs = [repeated, other]
    pooled = fit_pooled(runs, "IA,IE,CA", "IA,IE")
    doc = pooled_json(pooled, ["repeated.dat", "other.dat"], runs=runs)
    assert not doc["verdict"]["trusted"]
    (reason,) = [r for r in doc["verdict"]["reasons"] if r.startswith("repeated.dat")]
    assert "independent readings" in reason and "1.73x" in reason
    assert not any(r.startswith("other.dat") for r in doc["verdict"]["reasons"])
    clean = pooled_json(pooled, ["repeated.dat", "other.dat"], runs=[load_input(A), other])
    assert not any("independent readings" in r for r in clean["verdict"]["reasons"])
