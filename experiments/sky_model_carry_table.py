"""Do a night's harmonics persist to the next night? The sky model carried, diagnosed.

For each pair of consecutive nights of a telescope (``sky_model_table.NEXT_NIGHT``), the
regularised sky model and ``--terms auto`` fitted on the first night are carried to the
second, beside the standard terms (and TPOINT's own ``.mod`` where tests/data has one),
each refreshed there with IA and IE refitted and the rest held (exact leave-one-out RMS
on the second night, arcsec on the sky). The diagnosis: the carried harmonics' field
``h = Z c`` (what they add at the second night's stars) gets one more free coefficient,
its **persistence** ``rho``, fitted with IA and IE (least squares: ``rho = 1`` the
harmonics persist as fitted, 0 they are gone); the table gives ``rho``, that refresh's
LOO, and the LOO with the harmonics dropped (the sky model's standard terms only).

Writes ``experiments/results/sky_model_carry_table.json`` and ``.md``.

Usage::

    python experiments/sky_model_carry_table.py
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def _harmonic(name: str) -> bool:
    from isp_jax.models.tpoint.harmonics import harmonic_term

    return harmonic_term(name) is not None


def persistence(terms: dict, night) -> dict:
    """IA, IE and the carried harmonics' scale ``rho`` refitted on ``night``, the other
    terms held: ``rho``, its standard error, the exact LOO RMS; and the LOO with the
    harmonics dropped (module docstring)."""
    from isp_jax.selection.selection import design, loo_rms

    harmonics = [n for n in terms if _harmonic(n)]
    held = [n for n in terms if n not in harmonics and n not in ("IA", "IE")]
    target = design(night, ["IA", "IE"])[1]
    if held:
        target = target - design(night, held)[0] @ np.array([terms[n] for n in held])
    field = design(night, harmonics)[0] @ np.array([terms[n] for n in harmonics])
    index = design(night, ["IA", "IE"])[0]
    matrix = np.concatenate([index, field[:, None]], axis=1)
    theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
    sigma2 = float(np.sum((target - matrix @ theta) ** 2)) / (target.size - matrix.shape[1])
    se = float(np.sqrt(sigma2 * np.linalg.inv(matrix.T @ matrix)[-1, -1]))
    return {"rho": float(theta[-1]), "rho_se": se, "scaled_loo_rms_arcsec": loo_rms(matrix, target),
            "dropped_loo_rms_arcsec": loo_rms(index, target)}  # fmt: skip


def carry_table() -> list[dict]:
    import sky_model_table as table

    from isp_jax.io.modfile import read_mod
    from isp_jax.runtime.blas_threads import single_blas_thread

    rows = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            row = {"from": first, "to": second}
            for method in ("standard", "smooth", "auto"):
                terms = table._carried(first, method)["terms"]
                row[method] = {"held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                               "n_harmonics": sum(map(_harmonic, terms))}  # fmt: skip
                if row[method]["n_harmonics"]:
                    row[method] |= persistence(terms, night)
            mod = table.DATA / f"{first}_fauto.mod"
            if mod.is_file():
                saved = read_mod(mod)
                terms = dict(zip(saved.names, saved.values, strict=True))
                row["tpoint_fauto_mod"] = {
                    "held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                    "n_harmonics": sum(map(_harmonic, terms)),
                }
                if row["tpoint_fauto_mod"]["n_harmonics"]:
                    row["tpoint_fauto_mod"] |= persistence(terms, night)
            print(row, flush=True)
            rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    def cell(v, key):
        return f"{v[key]:.2f}" if key in v else "-"

    lines = ["Carried to the next night, IA and IE refreshed there, the rest held (exact LOO,"
             " arcsec); `rho`: the carried harmonics' scale refitted with IA and IE (± its"
             " SE); `scaled`: that refresh's LOO; `dropped`: the harmonics left out:", "",
             "| from -> to | standard | model | held | rho | scaled | dropped |",
             "|---|---:|---|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        for model in ("smooth", "auto", "tpoint_fauto_mod"):
            if model not in r:
                continue
            v = r[model]
            rho = f"{v['rho']:.2f} ± {v['rho_se']:.2f}" if "rho" in v else "-"
            lines.append(f"| {r['from']} -> {r['to']} | {r['standard']['held_loo_rms_arcsec']:.2f}"
                         f" | {model} ({v['n_harmonics']} harmonics) |"
                         f" {v['held_loo_rms_arcsec']:.2f} | {rho} |"
                         f" {cell(v, 'scaled_loo_rms_arcsec')} |"
                         f" {cell(v, 'dropped_loo_rms_arcsec')} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    rows = carry_table()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sky_model_carry_table.json").write_text(json.dumps(rows, indent=1) + "\n")
    (RESULTS / "sky_model_carry_table.md").write_text(markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
