"""Leave-one-night-out validation (``isp-jax validate``) as one library call: :func:`run`.

The nights are read (:func:`isp_jax.data.load_input`; no grid, no night twice), each is
held out in turn, the models made without it are refreshed on its first ``refresh`` stars
and scored on the others (:func:`isp_jax.selection.nights.validate_nights`). The result's
``to_json()`` is the table written by ``write(out)`` (one JSON file); not converged (exit
3) when a hierarchical chain did not converge (its rows are left out of the means).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from isp_jax._arguments import check_number, check_option
from isp_jax.errors import InputError, NotConvergedError
from isp_jax.report.summary import table_summary
from isp_jax.runtime.persistent import enable_default_cache
from isp_jax.selection.nights import HIERARCHICAL_STEPS, summarise, validate_nights
from isp_jax.workflows._nights import read_nights
from isp_jax.workflows._options import arg
from isp_jax.workflows.result import WorkflowResult

__all__ = ["run", "Validation", "table"]


@dataclass(frozen=True)
class Validation(WorkflowResult):
    """The leave-one-night-out table (:func:`run`): ``rows`` per held-out night and model,
    ``means`` over the held-out nights, and the options it was made with."""

    command: ClassVar[str] = "validate"
    output: ClassVar[str] = "file"

    refresh: int
    terms: str | None
    per_night: str
    nights: tuple[str, ...]
    noise: str | None
    rows: list
    means: list

    def to_json(self) -> dict:
        return {"refresh_stars": self.refresh, "terms": self.terms, "per_night": self.per_night,
                "nights": list(self.nights), "noise": self.noise, "rows": self.rows,
                "summary": self.means}  # fmt: skip

    @property
    def unsure(self) -> list[str]:
        """The held-out nights whose hierarchical chain did not converge."""
        return [r["held_out"] for r in self.rows if r.get("converged") is False]

    def _unsure_note(self) -> str:
        return ("NOT TRUSTED: the hierarchical chain did not converge (within --max-steps) "
                "for " + ", ".join(self.unsure) + "; left out of the means")  # fmt: skip

    def summary(self, out: Path | None = None) -> dict:
        stats = []
        for m in self.means:
            if m["rms_arcsec"] is None:
                continue
            stats += [{"label": f"{m['model']}: RMS", "value": m["rms_arcsec"], "unit": "arcsec"},
                      {"label": f"{m['model']}: inside 68 %", "value": m["inside_68"], "unit": ""},
                      {"label": f"{m['model']}: inside 95 %", "value": m["inside_95"],
                       "unit": ""}]  # fmt: skip
        headline = (f"leave-one-night-out over {len(self.nights)} nights, refreshed from the "
                    f"first {self.refresh} stars; mean over held-out nights:")  # fmt: skip
        notes = [] if out is None else [f"written: {out}"]
        if self.unsure:
            notes.insert(0, self._unsure_note())
        return table_summary("validate", headline, stats, notes=notes)

    def failure(self, out: Path | None = None) -> Exception | None:
        if not self.unsure:
            return None
        where = "" if out is None else f"; the table is written to {out}"
        return NotConvergedError(f"{self._unsure_note()}{where}")


def table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table (columns as wide as their longest label)."""
    wide_held = max([len("held out"), *(len(r["held_out"]) for r in rows)])
    wide_model = max([len("model"), *(len(_model_label(r)) for r in rows)])
    lines = [f"{'held out':>{wide_held}s} {'model':>{wide_model}s} stars RMS (arcsec)   68 %"
             "   95 %"]  # fmt: skip
    for r in rows:
        lines.append(
            f"{r['held_out']:>{wide_held}s} {_model_label(r):>{wide_model}s} {r['n_stars']:5d} "
            f"{r['rms_arcsec']:12.3f} {r['inside_68']:6.2f} {r['inside_95']:6.2f}"
            + ("  (not converged)" if r.get("converged") is False else "")
        )
    return "\n".join(lines)


def _model_label(row: dict) -> str:
    return f"{row['model']} ({row['chosen']})" if "chosen" in row else row["model"]


def run(
    nights: Sequence[str | os.PathLike],
    *,
    refresh: int = 5,
    terms: str | None = None,
    per_night: str = "IA,IE",
    hierarchical: bool = True,
    noise: str | None = None,
    max_steps: int | None = None,
    format: str | None = None,
    compile_cache: bool = True,
) -> Validation:
    """Leave-one-night-out validation of pointing models over ``nights`` (module docstring).

    Args:
        nights: TPOINT runs or MMT logs, one night each.
        refresh: the held-out night's first stars used to refresh (file order).
        terms: the model's TPOINT terms (default the mount's standard terms).
        per_night: the terms fitted per night and refreshed.
        hierarchical: also the hierarchical model (sampled once per held-out night).
        noise: the hierarchical model's noise, ``"shared"`` (default), ``"per-night"`` or
            ``"auto"`` (per held-out night, the one of larger evidence on its training nights).
        max_steps: the bound on each hierarchical chain (at least its first length).
        format: the input format (by content when None).

    Raises:
        InputError: a bad input or argument.
    """
    check_number(arg("refresh"), refresh, low=1, integer=True)
    check_option("max_steps", max_steps, command="validate")
    if max_steps is not None and max_steps < HIERARCHICAL_STEPS:
        raise InputError(f"--max-steps must be at least {HIERARCHICAL_STEPS} (the chain's "
                         f"first length), got {max_steps}")  # fmt: skip
    if compile_cache:
        enable_default_cache()
    nights = tuple(os.fspath(p) for p in nights)
    runs = read_nights(nights, format)
    labels = [Path(p).stem for p in nights]
    if len(set(labels)) != len(labels):
        labels = list(nights)
    rows = validate_nights(runs, refresh=refresh, terms=terms, per_night=per_night,
                           labels=labels, hierarchical=hierarchical, noise=noise,
                           max_steps=max_steps)  # fmt: skip
    return Validation(refresh=refresh, terms=terms, per_night=per_night, nights=nights,
                      noise=noise, rows=rows, means=summarise(rows))  # fmt: skip
