"""Two calibrations compared (``isp-jax compare``) as one library call: :func:`run`.

:func:`isp_jax.apply.load_model` twice, then :func:`isp_jax.apply.drift.compare`: each
term's drift (B minus A, arcsec), its sigma from both covariances and the drift in sigma,
and a joint chi-square verdict. The result's ``to_json()`` is the comparison ``write(out)``
writes (one JSON file); NOT TRUSTED (exit 3) when the verdict is not ``holds``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from isp_jax._arguments import check_path
from isp_jax.apply.drift import Drift, compare
from isp_jax.apply.model import load_model
from isp_jax.errors import NotTrustedError
from isp_jax.report.summary import table_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["run", "Comparison"]


@dataclass(frozen=True)
class Comparison(WorkflowResult):
    """The drift of ``current`` against ``baseline`` (:func:`run`): ``drift`` a
    :class:`~isp_jax.apply.drift.Drift`; ``baseline``, ``current`` the files as given."""

    command: ClassVar[str] = "compare"
    output: ClassVar[str] = "file"

    baseline: str
    current: str
    drift: Drift

    def to_json(self) -> dict:
        return {"baseline": self.baseline, "current": self.current} | self.drift.to_json()

    def summary(self, out: Path | None = None) -> dict:
        d = self.drift
        stats = []  # the one drift table: a row per term (A, B and sigma in its label)
        for n, b, c, x, s, z in zip(d.names, d.baseline, d.current, d.drift, d.sigma, d.z,
                                    strict=True):  # fmt: skip
            if b or c:
                label = f"{n} drift (A {b:.3f}, B {c:.3f}, sigma {s:.3f}, z {z:+.2f})"
                stats.append({"label": label, "value": float(x), "unit": "arcsec"})
        headline = f"{self.current} against {self.baseline}: drift verdict {d.verdict}"
        return table_summary("compare", headline, stats, notes=[d.reason])

    def failure(self, out: Path | None = None) -> Exception | None:
        if self.drift.verdict == "holds":
            return None
        return NotTrustedError(f"drift verdict {self.drift.verdict}: {self.drift.reason}")


def run(baseline: str | os.PathLike, current: str | os.PathLike) -> Comparison:
    """Compare the calibration ``current`` (model.json or .mod) with ``baseline``.

    Raises:
        InputError: a file that is not a calibration, or a path that is not one.
    """
    check_path("baseline", baseline)
    check_path("current", current)
    drift = compare(load_model(baseline), load_model(current))
    return Comparison(baseline=os.fspath(baseline), current=os.fspath(current), drift=drift)
