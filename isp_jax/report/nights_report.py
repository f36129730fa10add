"""The reports of several nights: the hierarchical model (``isp-jax sample A.dat B.dat ...``)
and the pooled fit (``isp-jax fit A.dat B.dat ...``).

:func:`nights_markdown` writes the verdict, the priors, the population's means and
spreads beside the unseen night's terms, the unseen night's noise and how to refresh its
model; :func:`write_nights_report` writes it as ``report.md`` and ``report.html`` with
the figure of the nights (:func:`isp_jax.report.plot_nights.plot_night_terms`).
:func:`pooled_markdown` and :func:`write_pooled_report`: the pooled fit's verdict, shared
terms and each night's own.
"""

from __future__ import annotations

from pathlib import Path

from isp_jax.outputs import atomic_write_text
from isp_jax.report.html import markdown_to_html
from isp_jax.report.plot_nights import plot_night_terms

__all__ = ["nights_markdown", "write_nights_report", "pooled_markdown", "write_pooled_report"]


def _noise_choice(choice: dict | None) -> str:
    """What chose the noise model under ``noise="auto"`` (posterior.json's
    ``noise.choice``), as a clause of the report's sentence; empty when it was given."""
    if choice is None:
        return ""
    if choice["log_bayes_factor"] is None:
        return (f", chosen by `--noise auto` (from {choice['nights']} night: no spread of the "
                "noise to learn, so shared)")  # fmt: skip
    return (f", chosen by `--noise auto` from the evidence of the {choice['nights']} nights "
            f"(log Bayes factor {choice['log_bayes_factor']:+.1f} for per-night noise over "
            "shared; equal prior odds)")  # fmt: skip


def nights_markdown(result: dict, model_names: tuple[str, str]) -> str:
    """The Markdown report of a hierarchical model (``posterior.json``'s ``result``);
    ``model_names``: the files of the unseen night's model."""
    d = result["diagnostics"]
    lines = [
        "# Hierarchical model of several nights", "",
        f"**Verdict: {'TRUSTED' if result['verdict']['trusted'] else 'NOT TRUSTED'}** "
        f"({d['message']}).", "",
        "Nights: " + ", ".join(f"`{n['source']}` ({n['n_stars']} stars)"
                               for n in result["nights"]) + ".", "",
        "Each night's terms are the population mean plus a deviation with spread tau "
        f"(priors: mu {result['priors']['mu']}, tau {result['priors']['tau']}, noise "
        f"{result['priors']['noise']}); noise model: {result['noise']['model']}"
        f"{_noise_choice(result['noise'].get('choice'))}.", "",
        "| term | population mean | 95 % interval | spread tau | unseen night | sd |",
        "|---|---:|---|---:|---:|---:|",
    ]  # fmt: skip
    for term in result["terms"]:
        pop, new = result["population"][term], result["unseen_night"]["terms"][term]
        lo, hi = pop["mean"]["ci95"]
        lines.append(f"| {term} | {pop['mean']['median']:+.3f} | [{lo:+.3f}, {hi:+.3f}] | "
                     f"{pop['spread']['median']:.3f} | {new['value']:+.3f} | "
                     f"{new['stderr']:.3f} |")  # fmt: skip
    noise = result["noise"]["new_night_arcsec"]
    pop = result["noise"].get("population")
    population = "" if pop is None else (
        f" Its population (written to `{model_names[0]}`): log s ~ normal("
        f"{pop['log_sigma_mean']:.3f}, {pop['log_sigma_sd']:.3f}^2), natural log of arcsec, "
        f"learned from {pop['n_nights']} nights.")  # fmt: skip
    lines += [
        "", f"Noise of an unseen night (per coordinate): median {noise['median']:.3f} arcsec, "
        f"95 % [{noise['ci95'][0]:.3f}, {noise['ci95'][1]:.3f}].{population}", "",
        f"The unseen night's model (`{model_names[0]}`, `{model_names[1]}`): the population "
        "means with the covariance Cov(mu) + E[T]; refresh it on a new night with "
        f"`isp-jax fit NIGHT.dat --from {model_names[0]} --refit IA,IE --prior-from-model`.",
        "", "![each night's terms](nights.png)", "",
    ]  # fmt: skip
    return "\n".join(lines)


def write_nights_report(out_dir, result: dict, model_names: tuple[str, str]) -> dict[str, Path]:
    """``nights.png``, ``report.md`` and ``report.html`` of ``result`` in ``out_dir``."""
    out_dir = Path(out_dir)
    plot_night_terms(result, out_dir / "nights.png")
    markdown = nights_markdown(result, model_names)
    atomic_write_text(out_dir / "report.md", markdown)
    title = "isp-jax hierarchical model of several nights"
    html = markdown_to_html(markdown, title=title, base_dir=out_dir)
    atomic_write_text(out_dir / "report.html", html)
    return {name: out_dir / name for name in ("nights.png", "report.md", "report.html")}


def pooled_markdown(result: dict) -> str:
    """The Markdown report of a pooled fit of several nights (its ``fit.json``)."""
    verdict = result["verdict"]
    lines = [
        "# Pooled fit of several nights",
        "",
        "**Verdict: TRUSTED**" if verdict["trusted"] else "**Verdict: NOT TRUSTED**",
        "",
    ]
    lines += [f"- {r}" for r in verdict["reasons"]] + ([""] if verdict["reasons"] else [])
    lines += [f"{len(result['sources'])} nights, {result['n_stars']} stars; sky RMS "
              f"{result['sky_rms_arcsec']:.3f} arcsec, per-coordinate scatter "
              f"{result['sigma_arcsec']:.3f} arcsec.", "", "## Shared terms", "",
              "| term | value | stderr | unit |", "|---|---|---|---|"]  # fmt: skip
    lines += [f"| {n} | {t['value']:+.4f} | {t['stderr']:.4f} | {t['unit']} |"
              for n, t in result["shared_terms"].items()]  # fmt: skip
    lines += ["", "## Each night", "", "| night | source | stars | term | value | stderr | "
              "model |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for k, night in enumerate(result["nights"]):
        for n, t in night["terms"].items():
            lines.append(f"| {k + 1} | `{Path(night['source']).name}` | {night['n_stars']} | "
                         f"{n} | {t['value']:+.4f} | {t['stderr']:.4f} | "
                         f"`{night['model_json']}` |")  # fmt: skip
    lines += ["", "Standard errors from the pooled least squares, scaled by its residual "
              "variance; the `.mod` files carry TPOINT's sigma convention.", ""]  # fmt: skip
    return "\n".join(lines) + "\n"


def write_pooled_report(out_dir, result: dict) -> dict[str, Path]:
    """``report.md`` and ``report.html`` of a pooled fit into ``out_dir``."""
    out_dir = Path(out_dir)
    markdown = pooled_markdown(result)
    atomic_write_text(out_dir / "report.md", markdown)
    html = markdown_to_html(markdown, title="isp-jax fit (several nights)")
    atomic_write_text(out_dir / "report.html", html)
    return {name: out_dir / name for name in ("report.md", "report.html")}
