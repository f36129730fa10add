"""experiments/sky_model_nights.py: the FDR list of the many-night models is chosen on the
training nights only, and its committed JSON says what the report and the guide say."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
RESULT = ROOT / "experiments" / "results" / "sky_model_nights.json"
COVERAGE = ROOT / "experiments" / "results" / "forecast_coverage.json"


def _script():
    spec = importlib.util.spec_from_file_location(
        "sky_model_nights", ROOT / "experiments" / "sky_model_nights.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _night(terms: dict, seed: int, n: int = 40):
    """A synthetic alt-az night of ``n`` stars with ``terms`` (arcsec) and 1" noise."""
    from isp_jax.io.tpoint_file import PointingRun
    from isp_jax.models.tpoint.terms import corrections
    from isp_jax.units import ARCSEC

    rng = np.random.default_rng(seed)
    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(np.radians(20), np.radians(80), n)
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, 1, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, 1, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


NIGHTLY = {"IA": 30.0, "IE": -20.0, "AN": 15.0, "AW": -10.0, "HECA2": 25.0}


def test_the_fold_choice_sees_the_training_nights_only():
    # three nights sharing HECA2 (harmonics to multiple 3, to be cheap); the held-out
    # night 0 replaced by one with a strong HACA3 instead: fold 0's list is unchanged
    # (night 0 is not in it), while the folds that train on the new night 0 change, taking
    # HACA3 (or, pooled with the other nights, a HACA3 product) up
    script = _script()
    runs = [_night(NIGHTLY | {"IA": 30.0 + 5 * k}, seed=k) for k in range(3)]
    before = script.fold_choices(runs, order=3)
    other = _night({"IA": 5.0, "IE": 3.0, "HACA3": 60.0}, seed=9)
    after = script.fold_choices([other, *runs[1:]], order=3)
    assert after[0] == before[0]
    assert all("HECA2" in names for names in before)
    assert after[1] != before[1] and after[2] != before[2]
    assert any(n.startswith("HACA3") for n in after[1]) and "HACA3" in after[2]


def test_one_training_nights_choice_is_fdrs_on_that_night():
    # the pooled construction with one training night is --terms fdr on it
    from isp_jax.selection import choice

    script = _script()
    run = _night(NIGHTLY, seed=4)
    data = choice.run_data(run, order=3)
    single = choice.fit_fdr(data, np.arange(data.n_stars))[1]["selection"].names
    assert "HECA2" in single
    assert script.training_choice([run], order=3) == tuple(single)


@pytest.fixture(scope="module")
def table():
    return json.loads(RESULT.read_text())


def test_the_standard_rows_are_validates_of_forecast_coverage(table):
    # the standard terms scored here are validate's own rows (forecast_coverage.json, the
    # same machinery run by validate_nights): each held-out night's pooled and chosen rows
    coverage = json.loads(COVERAGE.read_text())["noise_models"]["shared"]
    for name, t in table["telescopes"].items():
        theirs = {(r["held_out"], r["model"]): r for r in coverage[name]["rows"]}
        mine = [r for r in t["rows"]["standard"]
                if r["model"] in ("pooled", "chosen single night")]  # fmt: skip
        assert len(mine) == 2 * len(t["nights"])
        for r in mine:
            other = theirs[r["held_out"], r["model"]]
            for k in ("rms_arcsec", "inside_68", "inside_95"):
                np.testing.assert_allclose(r[k], other[k], rtol=1e-9)


def test_the_recorded_fdr_list_is_the_training_nights_choice(table):
    # one real fold recomputed: AuxTel with 2022-04-06 held out, fdr on the three 2020 nights
    from isp_jax.data import load_input

    script = _script()
    t = table["telescopes"]["AuxTel"]
    train = [load_input(ROOT / "tests" / "data" / f"{n}.dat", None, setup="altaz")
             for n in t["nights"] if n != "auxtel_20220406"]  # fmt: skip
    assert list(script.training_choice(train)) == t["fdr_terms"]["auxtel_20220406"]


def test_what_other_nights_chose_does_not_help_inside_the_many_night_models(table):
    # the paired figures recomputed from the rows with numpy; on neither telescope does
    # the chosen list predict better than the standard terms beyond noise (z < -2) in any
    # model, and on AuxTel the pooled model is worse beyond it
    script = _script()
    for name, t in table["telescopes"].items():
        for model, p in t["paired"].items():
            rms = {m: {r["held_out"]: r["rms_arcsec"] for r in t["rows"][m]
                       if r["model"] == model and r.get("converged", True)}
                   for m in ("fdr", "standard")} if model != script.MODELS[0] else None  # fmt: skip
            if rms is not None:
                log = np.log([rms["fdr"][n] / rms["standard"][n] for n in p["nights"]])
                np.testing.assert_allclose(p["mean_log_ratio"], log.mean(), rtol=1e-9)
                np.testing.assert_allclose(p["se"], log.std(ddof=1) / np.sqrt(log.size),
                                           rtol=1e-9)  # fmt: skip
            assert p["z"] > -2, (name, model)
    assert table["telescopes"]["AuxTel"]["paired"]["pooled"]["z"] > 2
    # the hierarchical rows are of converged chains (validate's defaults), both lists
    hier = [r for t in table["telescopes"].values() for m in ("standard", "fdr")
            for r in t["rows"][m] if r["model"] == "hierarchical"]  # fmt: skip
    assert len(hier) == 16 and all(r["converged"] for r in hier)


def test_the_guides_paragraph_states_the_json(table):
    # every decimal figure of the guide's paragraph is one of the JSON's, as it rounds it
    import re

    guide = (ROOT / "docs" / "guides" / "pointing-tpoint.md").read_text()
    start = guide.index("Nor does a list chosen on other nights help")
    paragraph = guide[start : guide.index("\n\n", start)]
    found = []

    def walk(x):
        if isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)
        elif isinstance(x, float):
            found.extend([x, 100 * x])

    walk(table)
    figures = re.findall(r"(\d+\.\d+)″|ratio (\d+\.\d+)|log (\d+\.\d+)|z (\d+\.\d+)", paragraph)
    figures = [next(f for f in group if f) for group in figures]
    assert len(figures) >= 18
    for text in figures:
        decimals = len(text.split(".")[1])
        assert any(round(x, decimals) == float(text) for x in found), text
    for text in re.findall(r"(\d+) % against (\d+) %", paragraph)[0]:
        assert any(round(x) == int(text) for x in found), text
