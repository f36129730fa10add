"""``design`` reserves check poses for the lack-of-fit test, compares its plan with the
baselines in like quantities, and is NOT TRUSTED (exit 3) when the plan cannot determine a
term by the fit's own rule."""

from __future__ import annotations

import json

import numpy as np
import pytest

from isp_jax.cli import main
from isp_jax.design.plan import candidate_poses, design


def test_check_pose_choice_is_maximin_in_degrees():
    """Two planned poses in a 5 x 5 lattice: the first check pose is the lattice point
    farthest from both, the next the farthest from all three (numpy, here)."""
    from types import SimpleNamespace

    from isp_jax.design.candidates import choose_check_poses

    a, b = np.meshgrid(np.radians(np.arange(-20, 21, 10.0)), np.radians(np.arange(-20, 21, 10.0)))
    cand = SimpleNamespace(first=a.ravel(), second=b.ravel())
    taken = np.radians([[-20.0, -20.0], [5.0, -10.0]])
    check = np.degrees(choose_check_poses(cand, taken, 2))
    np.testing.assert_allclose(check[0], [-20.0, 20.0])  # 39.1 deg from (5, -10)
    points = np.degrees(np.stack([cand.first, cand.second], 1))
    nearest = np.min(np.linalg.norm(points[:, None] - np.vstack([np.degrees(taken), check[:1]]),
                                    axis=2), axis=1)  # fmt: skip
    assert np.min(
        np.linalg.norm(np.vstack([np.degrees(taken), check[:1]]) - check[1], axis=1)
    ) == pytest.approx(nearest.max())


def test_the_design_summary_compares_like_with_like():
    from isp_jax.report.summary import design_summary

    plan = {
        "n_poses": 12,
        "predicted_stderr_arcsec": {"a": 1.0, "b": 3.0},
        "max_predicted_error_arcsec": 2.0,
        "verdict": {"trusted": True, "reasons": []},
        "baselines": {
            "uniform": {
                "n_poses": 12,
                "max_predicted_error_arcsec": 4.0,
                "predicted_stderr_arcsec": {"a": 2.0, "b": 5.0},
            }
        },
    }
    stats = {row["label"]: row["value"] for row in design_summary(plan)["statistics"]}
    envelope = "largest predicted error over the envelope"
    assert stats == {
        "largest term stderr, this plan (12 poses)": 3.0,
        "largest term stderr, uniform (12 poses)": 5.0,
        f"{envelope}, this plan (12 poses)": 2.0,
        f"{envelope}, uniform (12 poses)": 4.0,
    }


@pytest.fixture(scope="module")
def plan():
    return design(n_poses=10, check_poses=3, restarts=2, refine_steps=0)


@pytest.mark.slow
def test_check_poses_are_the_candidates_farthest_from_the_plan(plan):
    """Each check pose is, in turn, the candidate farthest (degrees) from every pose chosen
    before it: numpy's maximin over the same candidates."""
    first, second = candidate_poses(plan.dm, plan.envelope)
    points = np.degrees(np.stack([first, second], axis=1))
    checks = np.degrees(np.stack([plan.check_first_rad, plan.check_second_rad], axis=1))
    assert plan.result.n_poses == 13 and len(checks) == 3
    taken = [p for p in np.degrees(np.stack([plan.first_rad, plan.second_rad], axis=1))
             if not any(np.allclose(p, c) for c in checks)]  # fmt: skip
    assert len(taken) == 10
    for check in checks:
        nearest = np.min(np.linalg.norm(points[:, None, :] - np.array(taken)[None], axis=2), 1)
        best = nearest.max()
        own = np.min(np.linalg.norm(np.array(taken) - check, axis=1))
        assert own == pytest.approx(best, abs=1e-9)
        taken.append(check)
    assert plan.to_json()["n_check_poses"] == 3


@pytest.mark.slow
def test_the_verdict_follows_the_fits_determined_rule(plan):
    assert plan.to_json()["verdict"]["trusted"]
    noisy = design(n_poses=8, noise_arcsec=100.0, restarts=1, refine_steps=0)
    verdict = noisy.to_json()["verdict"]
    worst = max(noisy.result.stderr_arcsec.values())
    assert worst > 60 and not verdict["trusted"]
    assert f"± {worst:.3g} arcsec" in verdict["reasons"][0]


@pytest.mark.slow
def test_cli_design_exits_3_for_a_plan_that_cannot_determine_a_term(tmp_path, capsys):
    out = tmp_path / "plan"
    code = main(["design", "--n-poses", "8", "--noise-arcsec", "100", "--restarts", "1",
                 "--out", str(out)])  # fmt: skip
    assert code == 3
    printed = capsys.readouterr()
    assert "verdict: NOT TRUSTED" in printed.out and "not trusted" in printed.err
    assert not json.loads((out / "design.json").read_text())["verdict"]["trusted"]
    # like with like: every plan's largest term stderr, then its largest predicted error
    labels = [line.strip() for line in printed.out.splitlines() if "largest" in line]
    assert [label.split(",")[0] for label in labels] == ["largest term stderr"] * 3 + [
        "largest predicted error over the envelope"] * 3  # fmt: skip


@pytest.mark.slow
def test_the_refinement_improves_a_plan_without_a_minimum_spacing():
    """At ``min_spacing_deg=0`` the refinement pulled poses onto each other, which the exact
    check refuses: it now keeps them distinct and improves on the exchange."""
    d = design(n_poses=21, envelope="-30:30,-20:20", noise_arcsec=2.0, restarts=3)
    assert d.refined and d.result.criterion_value < d.exchange_value


@pytest.mark.parametrize(("command", "argv", "dest", "value"), [
    ("design", ["--n-poses", "3", "--envelope", "-30:30,-20:20"], "envelope", "-30:30,-20:20"),
    ("sweep", ["--omega", "-10:10:5", "--alpha", "-5:5:3"], "omega", "-10:10:5"),
    ("predict", ["m.json", "--grid", "-40:40:20,-20:10:15"], "grid", "-40:40:20,-20:10:15"),
    ("design", ["--n-poses", "3", "--check-poses", "2"], "check_poses", 2),
])  # fmt: skip
def test_values_starting_with_a_minus_are_values_on_every_command(command, argv, dest, value):
    from isp_jax.cli import _build_parser

    args = _build_parser([command]).parse_args([command, *argv, "--out", "x"])
    assert getattr(args, dest) == value
