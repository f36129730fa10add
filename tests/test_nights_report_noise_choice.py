"""The hierarchical report says what chose its noise model under ``--noise auto``."""

from isp_jax.report.nights_report import nights_markdown


def _result(choice):
    noise = {"model": "per-night" if choice and choice["log_bayes_factor"] else "shared",
             "new_night_arcsec": {"median": 0.8, "ci95": [0.5, 1.3]}}  # fmt: skip
    if choice is not None:
        noise["choice"] = choice
    term = {"mean": {"median": 1.0, "ci95": [0.5, 1.5]}, "spread": {"median": 0.2}}
    return {"diagnostics": {"message": "converged"}, "verdict": {"trusted": True},
            "nights": [{"source": "a.dat", "n_stars": 80}, {"source": "b.dat", "n_stars": 90}],
            "priors": {"mu": "flat", "tau": "half-Cauchy", "noise": "log-uniform"},
            "noise": noise, "terms": ["IA"], "population": {"IA": term},
            "unseen_night": {"terms": {"IA": {"value": 1.0, "stderr": 0.3}}}}  # fmt: skip


def _sentence(choice):
    text = nights_markdown(_result(choice), ("model.json", "model.mod"))
    return next(line for line in text.splitlines() if "noise model:" in line)


def test_auto_says_the_evidence_that_chose_per_night_noise():
    line = _sentence({"noise": "per-night", "log_bayes_factor": 4.64, "nights": 3,
                      "evidence": None})  # fmt: skip
    assert "noise model: per-night, chosen by `--noise auto`" in line
    assert "the 3 nights" in line and "log Bayes factor +4.6 for per-night" in line


def test_auto_on_one_night_says_why_shared_and_a_given_model_says_nothing_more():
    one = _sentence({"noise": "shared", "log_bayes_factor": None, "nights": 1, "evidence": None})
    assert "noise model: shared, chosen by `--noise auto` (from 1 night" in one
    assert _sentence(None).endswith("noise model: shared.")
