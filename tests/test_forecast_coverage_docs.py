"""The README's and the pointing guide's held-out coverage (issue 29) are what
``experiments/forecast_coverage.py`` makes of the committed
``experiments/results/forecast_coverage.json``, and that JSON's means are its rows'."""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location(
        "forecast_coverage", ROOT / "experiments" / "forecast_coverage.py")  # fmt: skip
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_guide_and_table_are_generated_from_the_committed_json():
    gen = _script()
    result = json.loads(gen.RESULT.read_text(encoding="utf-8"))
    for path, block in ((gen.README, gen.readme_block), (gen.GUIDE, gen.guide_block)):
        text = path.read_text(encoding="utf-8")
        assert gen.BEGIN in text and gen.END in text, path.name
        assert gen.rewrite(text, block(result)) == text, "run experiments/forecast_coverage.py"
    assert gen.TABLE.read_text(encoding="utf-8") == gen.markdown_table(result) + "\n"
    assert len(gen.README.read_text(encoding="utf-8").splitlines()) <= 150
    assert "4.96" not in gen.README.read_text(encoding="utf-8")  # the stale sentence is gone


def test_a_changed_number_changes_the_docs():
    gen = _script()
    result = json.loads(gen.RESULT.read_text(encoding="utf-8"))
    changed = copy.deepcopy(result)
    for m in changed["noise_models"][changed["default_noise"]]["MMT"]["summary"]:
        if m["model"] == "hierarchical":
            m["inside_68"] += 0.1
    assert gen.readme_block(changed) != gen.readme_block(result)
    assert gen.guide_block(changed) != gen.guide_block(result)


def test_the_json_means_are_its_rows_means_and_its_default_the_packages():
    from isp_jax.selection.hierarchical import DEFAULT_NOISE

    gen = _script()
    result = json.loads(gen.RESULT.read_text(encoding="utf-8"))
    assert result["default_noise"] == DEFAULT_NOISE
    assert set(result["noise_models"]) == set(gen.NOISE_MODELS)
    for models in result["noise_models"].values():
        assert set(models) == set(gen.TELESCOPES)
        for got in models.values():
            for m in got["summary"]:
                if m["model"].startswith("single night carried"):
                    continue
                rows = [r for r in got["rows"] if r["model"] == m["model"]
                        and r.get("converged", True)]  # fmt: skip
                assert m["n_nights"] == len(rows) == len(got["nights"]) - len(m["excluded"])
                for key in ("rms_arcsec", "inside_68", "inside_95"):
                    assert m[key] == np.mean([r[key] for r in rows])


def test_the_validate_help_states_the_librarys_defaults():
    from isp_jax.cli import validate
    from isp_jax.selection import hierarchical, nights

    assert validate.DEFAULT_NOISE == hierarchical.DEFAULT_NOISE
    assert validate.HIERARCHICAL_STEPS == nights.HIERARCHICAL_STEPS
    assert validate.HIERARCHICAL_MAX_STEPS == nights.HIERARCHICAL_MAX_STEPS


def test_auto_noise_rows_are_the_chosen_models_rows():
    """Each held-out night's ``auto`` row is the row of the noise model it chose, and the
    choice is said (the model and its log Bayes factor's sign agree)."""
    gen = _script()
    result = json.loads(gen.RESULT.read_text(encoding="utf-8"))
    auto = result["noise_models"]["auto"]
    for telescope, got in auto.items():
        for row in (r for r in got["rows"] if r["model"] == "hierarchical"):
            assert (row["noise_log_bayes_factor"] > 0) == (row["noise_model"] == "per-night")
            chosen = result["noise_models"][row["noise_model"]][telescope]["rows"]
            same = next(r for r in chosen if r["model"] == "hierarchical"
                        and r["held_out"] == row["held_out"])  # fmt: skip
            for key in ("rms_arcsec", "inside_68", "inside_95", "converged"):
                assert row[key] == pytest.approx(same[key], rel=1e-9), (telescope, key)
