"""One suite over every registered model kind and mount (:data:`isp_jax.kinds.KINDS`).

The cases come from the registry: each kind on a grid of every setup it fits
(``grid_setups``; the kinematic kind: every built-in setup, ``altaz`` and ``equat``
included) and on a pointing run of every mount, when it fits runs. A new kind is
tested here without a line of this file changing. For each case the truth is drawn,
the observations are the kind's own readouts at the truth (its one forward model), and:

- the residuals vanish at the truth;
- at other values the residuals are the observed minus the readouts (arcsec; on the sky
  for a run), to second order where terms are evaluated at the observed position;
- ``correct`` inverts the readouts (kinds that cannot be inverted say so);
- the problem's names are the catalog's.
"""

import numpy as np
import pytest

from isp_jax import build_problem
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.correction import correct
from isp_jax.data import Grid
from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import SUPPORTED_MOUNT, PointingRun
from isp_jax.kinds import KINDS, MOUNTS, mount_of
from isp_jax.models.setups import SETUPS, load_setup
from isp_jax.units import ARCSEC, DEG, wrap_angle

TRUTH_ARCSEC = 20.0
#: how far the values of the "other values" check are from the truth, arcsec
STEP_ARCSEC = 2.0


def _cases():
    cases = []
    for name, kind in KINDS.items():
        if kind.accepts("grid"):
            cases += [(name, "grid", s) for s in (kind.grid_setups or tuple(SETUPS))]
        if kind.accepts("run"):
            cases += [(name, "run", m) for m in MOUNTS]
    return cases


CASES = _cases()


def _poses(setup, rng, n=40):
    """Envelope poses well inside the joints' ranges (and an autocollimator's field)."""
    ranges = [setup.joint_of(c).range_deg for c in setup.envelope]
    span = [(max(lo, -150.0), min(hi, 150.0)) for lo, hi in ranges]
    if setup.target == "mirror":  # the paper's grid: a mirror seen by the autocollimator
        span = [(-60.0, 60.0), (-40.0, 40.0)]
    first = rng.uniform(*span[0], n) * DEG
    second = rng.uniform(max(span[1][0], 15.0), min(span[1][1], 75.0), n) * DEG
    return first, second


def _template(kind, what, where, rng):
    """The source of a case with placeholder observations (ideal readouts)."""
    if what == "grid":
        setup = load_setup(where)
        first, second = _poses(setup, rng)
        commands = setup.pose_commands(first, second)
        az, el = (np.asarray(x) for x in kind.ideal(setup, commands))
        return Grid.from_poses(setup, first, second, readout_az=az, readout_el=el)
    first, second = _poses(load_setup(where), rng)
    if mount_of(where).equatorial:  # stars above the horizon of the site (latitude 31.7)
        first = first * (60.0 / 150.0)
    options = (SUPPORTED_MOUNT,) if not mount_of(where).equatorial else ("EQUAT",)
    return PointingRun(first, second, first, second, np.zeros(first.shape, dtype=bool),
                       options=options, site={"latitude_deg": 31.7}, mount=where)  # fmt: skip


def _observed(source, calibration, values):
    """``source`` with the observations the calibration reads at ``values`` (arcsec)."""
    readout = calibration.readout_fn()
    if isinstance(source, Grid):
        az, el = (np.asarray(x) for x in readout(values, calibration.complete(source)))
        return Grid(source.commands, az, el)
    first, second = calibration.commands
    x, y = (np.asarray(v) for v in readout(values, {first: source.raw_az, second: source.raw_el}))
    import dataclasses

    return dataclasses.replace(source, obs_az=x, obs_el=y)


def _second_order(theta, expect) -> float:
    """How far a run's residuals may be from observed minus readout (arcsec).

    The residuals evaluate the terms at the observed position, the readout at its own:
    they differ by (the terms' size) x (their basis's slope, at most 1/sin² E = 15 for
    cot E above 15 deg) x (the distance between the two positions, the residual): a
    product of two small numbers.
    """
    slope = 1.0 / np.sin(15.0 * DEG) ** 2
    return float(np.sum(np.abs(theta)) * slope * np.max(np.abs(expect)) * ARCSEC) + 1e-9


@pytest.fixture(params=CASES, ids=lambda c: "-".join(c))
def case(request, rng):
    name, what, where = request.param
    kind = KINDS[name]
    source = _template(kind, what, where, rng)
    template = build_problem(source, model=name, setup=where if what == "grid" else "paper")
    truth = rng.normal(0.0, TRUTH_ARCSEC, template.n_params)
    calibration = Calibration.from_problem(template, truth)
    observed = _observed(source, calibration, truth)
    problem = build_problem(
        observed, model=name, setup=where if what == "grid" else "paper", free=template.names
    )
    return kind, what, observed, problem, truth


def test_zero_residual_at_the_truth(case):
    _, _, _, problem, truth = case
    assert np.max(np.abs(np.asarray(problem.residuals(truth)))) < 1e-6


def test_readout_and_residual_agree(case, rng):
    """The residual at other values is observed minus the readout there (arcsec)."""
    _, what, observed, problem, truth = case
    theta = truth + rng.normal(0.0, STEP_ARCSEC, truth.shape)
    calibration = Calibration.from_problem(problem, theta)
    residual = np.asarray(problem.residuals(theta))
    if what == "grid":
        az, el = calibration.readout_fn()(theta, calibration.complete(observed))
        expect = [wrap_angle(observed.readout_az - az), observed.readout_el - el]
        expect = np.concatenate([expect[k] for k, c in enumerate(("az", "el"))
                                 if c in problem.channels]) / ARCSEC  # fmt: skip
        np.testing.assert_allclose(residual, expect, rtol=0, atol=1e-9)
    else:
        first, second = calibration.commands
        x, y = calibration.readout_fn()(theta, {first: observed.raw_az, second: observed.raw_el})
        sky = wrap_angle(observed.obs_az - x) * np.cos(observed.obs_el)
        expect = np.concatenate([sky, observed.obs_el - y]) / ARCSEC
        np.testing.assert_allclose(residual, expect, rtol=0, atol=_second_order(theta, expect))
        assert np.max(np.abs(residual)) > 10 * _second_order(theta, expect)  # not vacuous


def test_the_inverse_round_trips(case):
    """``correct`` gives the commands whose readout is the target (the forward model's)."""
    kind, what, observed, problem, truth = case
    calibration = Calibration.from_problem(problem, truth)
    if kind.not_invertible:
        with pytest.raises(InputError):
            correct(calibration, 0.0, 0.0)
        return
    if what == "grid":
        commands = calibration.complete(observed)
        target = observed.readout_az, observed.readout_el
    else:
        commands = dict(zip(calibration.commands, (observed.raw_az, observed.raw_el), strict=True))
        target = observed.obs_az, observed.obs_el
    given = {k: v for k, v in commands.items() if k not in calibration.solved_commands}
    found = correct(calibration, *target, given=given or None)
    assert np.all(found.status != "no_solution")
    az, el = calibration.readout_fn()(truth, found.commands)
    assert np.max(np.abs(wrap_angle(az - target[0]))) / ARCSEC < 1e-6
    assert np.max(np.abs(el - target[1])) / ARCSEC < 1e-6
    for name in calibration.solved_commands:
        np.testing.assert_allclose(found.commands[name], commands[name], rtol=0, atol=1e-6 * ARCSEC)


def test_catalog_names_are_the_problem_names(case):
    kind, what, observed, problem, _ = case
    catalog = kind.term_names(problem.setup)
    assert set(problem.names) <= set(catalog)
    assert tuple(problem.names) == tuple(kind.default_free(observed, problem.setup))
    if what == "grid":  # every other term is held: free and fixed are the whole catalog
        assert set(problem.names) | set(problem.fixed) == set(catalog)
        assert set(problem.info.units) == set(catalog)


def test_the_cases_cover_every_kind_and_mount():
    assert {c[0] for c in CASES} == set(KINDS)
    assert {m for _, what, m in CASES if what == "run"} == set(MOUNTS)
    assert {"altaz", "equat"} <= {s for n, what, s in CASES if what == "grid" and n == "kinematic"}


@pytest.mark.parametrize("mount", list(MOUNTS))
def test_a_mount_chain_with_linear_terms_is_the_fixed_point_of_its_forward_model(mount, rng):
    """The kinematic chain of a mount with TPOINT's non-rigid terms beside it (the forward
    model's offset): zero residual at the truth, and the fit's residuals are the
    observed minus the readouts at other values (to second order)."""
    from isp_jax.kinds.kinematic import mount_model

    source = _template(KINDS["kinematic"], "run", mount, rng)
    free = (*mount_model(mount).DEFAULT_FREE, *mount_model(mount).LINEAR_TERMS[:2])
    template = build_problem(source, model="kinematic", free=free)
    truth = rng.normal(0.0, TRUTH_ARCSEC, template.n_params)
    observed = _observed(source, Calibration.from_problem(template, truth), truth)
    problem = build_problem(observed, model="kinematic", free=free)
    assert np.max(np.abs(np.asarray(problem.residuals(truth)))) < 1e-6
    theta = truth + rng.normal(0.0, STEP_ARCSEC, truth.shape)
    calibration = Calibration.from_problem(problem, theta)
    first, second = calibration.commands
    x, y = calibration.readout_fn()(theta, {first: observed.raw_az, second: observed.raw_el})
    sky = wrap_angle(observed.obs_az - x) * np.cos(observed.obs_el)
    expect = np.concatenate([sky, observed.obs_el - y]) / ARCSEC
    bound = _second_order(theta, expect)
    np.testing.assert_allclose(np.asarray(problem.residuals(theta)), expect, rtol=0, atol=bound)


def test_each_structure_has_its_own_stable_program_key(case):
    """The command line keeps compiled fits across processes under the residual function's
    stable key (``isp_jax.runtime.kept.stable_key``): every kind's residuals have one, naming the
    kind, so two kinds never share a kept program."""
    from isp_jax.runtime.kept import stable_key

    kind, _, _, problem, _ = case
    key = stable_key(problem.residual_fn)
    assert key is not None
    assert f"{type(kind).__qualname__}.forward" in key
    others = [k for k in KINDS.values() if k is not kind]
    assert not any(f"{type(k).__qualname__}.forward" in key for k in others)
