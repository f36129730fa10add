"""An interactive pointing session over one run, as a TPOINT user works: ``PointingSession``.

TPOINT's loop is: read a run, ``USE`` and ``LOSE`` terms, ``MASK`` and ``UNMASK``
stars, ``FIT``, look at the residuals, repeat. Here::

    s = isp_jax.PointingSession("tests/data/auxtel_20220406.dat")  # the standard terms
    s.fit()                       # a FitResult: terms, errors, verdict
    s.add("HESE3").mask(14).fit() # USE a harmonic, MASK the star of file line 14, FIT
    s.plot("sky.svg")             # residual arrows on the sky (or "axes", "histogram")
    s.write("out")                # the result folder of ``isp-jax fit`` for this state

A refit is one linear solve (TPOINT's terms are linear in their coefficients,
:func:`isp_jax.fitting.linear.solve_linear`) of the whitened residuals and Jacobian of
one compiled program per term list, kept in memory (:mod:`isp_jax.runtime`): masking
or unmasking a star, or coming back to a term list, compiles nothing.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from isp_jax.build import build_problem
from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.fitting.single import fit
from isp_jax.io.source import is_source
from isp_jax.kinds import mount_of
from isp_jax.models.tpoint.terms import parse_terms
from isp_jax.pointing.sky_statistics import sky_stats
from isp_jax.report import plot_pointing
from isp_jax.report.svg import SvgFile
from isp_jax.selection.selection import design, loo_rms
from isp_jax.workflows.fit import calibrate

__all__ = ["PointingSession"]


class PointingSession:
    """One pointing run, a term list and a mask, refitted on demand (module docstring).

    Args:
        source: a TPOINT run or MMT log path, or a ``PointingRun``.
        terms: the starting terms (``"IA,IE,..."`` or a list); default the mount's
            standard terms.
    """

    def __init__(self, source, terms: str | Sequence[str] | None = None):
        run = source if is_source(source) else load_input(source)
        if run.source_kind != "run":
            raise InputError("a PointingSession needs a pointing run (TPOINT file or MMT log)")
        self.run = run
        self.mount = mount_of(run).name
        words = terms.split(",") if isinstance(terms, str) else terms
        self._terms = list(parse_terms(None if words is None else list(words), self.mount))
        self._masked = np.asarray(run.masked, bool).copy()
        self._result = None

    # ------------------------------------------------------------------ state

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms fitted, in order."""
        return tuple(self._terms)

    @property
    def masked_lines(self) -> tuple[int, ...]:
        """The file lines of the stars not fitted."""
        return tuple(int(x) for x in np.asarray(self.run.lines)[self._masked])

    @property
    def current_run(self):
        """The run with this session's mask."""
        return dataclasses.replace(self.run, masked=self._masked.copy())

    def add(self, *names: str) -> PointingSession:
        """Fit these terms too (TPOINT ``USE``); unknown names are an InputError."""
        new = [n for n in parse_terms(list(names), self.mount) if n not in self._terms]
        self._terms += new
        self._result = None if new else self._result
        return self

    def remove(self, *names: str) -> PointingSession:
        """Stop fitting these terms (TPOINT ``LOSE``); a name not fitted is an InputError."""
        wanted = [n.strip().upper() for n in names]
        missing = [n for n in wanted if n not in self._terms]
        if missing:
            raise InputError(f"not fitted: {', '.join(missing)} (terms: {', '.join(self._terms)})")
        self._terms = [n for n in self._terms if n not in wanted]
        self._result = None
        return self

    def mask(self, *lines: int) -> PointingSession:
        """Leave out the stars of these file lines (TPOINT ``MASK``)."""
        self._set_mask(lines, True)
        return self

    def unmask(self, *lines: int) -> PointingSession:
        """Fit the stars of these file lines again (TPOINT ``UNMASK``), ``;`` lines too."""
        self._set_mask(lines, False)
        return self

    def _set_mask(self, lines, value: bool) -> None:
        all_lines = np.asarray(self.run.lines)
        wanted = [int(x) for x in lines]
        missing = [x for x in wanted if x not in set(all_lines.tolist())]
        if missing:
            raise InputError(f"line(s) {', '.join(map(str, missing))} hold no observation",
                             path=self.run.source)  # fmt: skip
        self._masked[np.isin(all_lines, wanted)] = value
        self._result = None

    # ------------------------------------------------------------------ fit

    def problem(self):
        """The TPOINT :class:`~isp_jax.problem.Problem` of the current terms and mask."""
        if not self._terms:
            raise InputError("no terms to fit: add some (s.add('IA', 'IE'))")
        return build_problem(self.current_run, model="tpoint", free=list(self._terms))

    def fit(self):
        """Fit the current terms to the fitted stars: a :class:`~isp_jax.fitting.FitResult`."""
        self._result = fit(self.problem())
        return self._result

    @property
    def result(self):
        """The fit of the current state (fitted now if anything changed since)."""
        return self._result if self._result is not None else self.fit()

    def statistics(self) -> dict:
        """Sky RMS, population SD and per-coordinate RMS of the fitted stars, arcsec, and
        the exact leave-one-star-out RMS of the term list (``loo_rms_arcsec``)."""
        result = self.result
        stats = sky_stats(result.problem, result.value)
        return stats | {"loo_rms_arcsec": loo_rms(*design(self.current_run, self._terms))}

    def residuals(self) -> dict[str, np.ndarray]:
        """Per star: file line, observed azimuth and elevation (deg), the on-sky residuals
        after the fit (``r_az`` = dA cos E, ``r_el`` = dE, arcsec) and the mask."""
        result = self.result
        n = self.run.n_obs
        raw = np.asarray(result.problem.residual_fn(result.value, result.problem.data))
        return {
            "line": np.asarray(self.run.lines), "az_deg": np.degrees(self.run.obs_az),
            "el_deg": np.degrees(self.run.obs_el), "r_az": raw[:n], "r_el": raw[n:2 * n],
            "masked": self._masked.copy(),
        }  # fmt: skip

    # ------------------------------------------------------------------ look and keep

    def plot(self, path: str | os.PathLike, kind: str = "sky") -> SvgFile:
        """Write a residual plot of the current fit to ``path`` (SVG, the fit's figures):
        ``"sky"`` (arrows before and after the fit), ``"axes"`` (against both coordinates)
        or ``"histogram"``; masked stars drawn as hollow grey rings. Returns the written
        file (``.path``), which a notebook shows as the figure."""
        if kind not in ("sky", "axes", "histogram"):
            raise InputError(f"kind must be 'sky', 'axes' or 'histogram', got {kind!r}")
        if Path(path).suffix.lower() != ".svg":
            raise InputError(f"path: the plots are SVG files, name one *.svg, got {str(path)!r}")
        return SvgFile(Path(self._plot(Path(path), kind)))

    def _plot(self, path: Path, kind: str) -> Path:
        r = self.residuals()
        if kind == "sky":
            before = np.asarray(self.result.problem.residual_fn(
                np.zeros(len(self._terms)), self.result.problem.data))  # fmt: skip
            n = self.run.n_obs
            panels = {"before fit": (before[:n], before[n:2 * n]),
                      "after fit": (r["r_az"], r["r_el"])}  # fmt: skip
            return plot_pointing.plot_sky_residuals(self.run.obs_az, self.run.obs_el, panels,
                                                    path, masked=r["masked"])  # fmt: skip
        if kind == "axes":
            return plot_pointing.plot_residuals_vs_axes(
                self.run.obs_az, self.run.obs_el, r["r_az"], r["r_el"], path, masked=r["masked"]
            )
        return plot_pointing.plot_residual_histogram(r["r_az"], r["r_el"], path,
                                                     masked=r["masked"])  # fmt: skip

    def write(self, out: str | os.PathLike, **options):
        """The result folder of ``isp-jax fit`` for the current terms and mask
        (:func:`isp_jax.workflows.fit.calibrate`; ``options`` as its keywords)."""
        return calibrate(self.current_run, terms=",".join(self._terms), out=out, **options)

    def summary(self) -> str:
        """A TPOINT-style table: each term's value and standard error, then the statistics."""
        result, stats = self.result, self.statistics()
        err = [None] * len(result.names) if result.stderr is None else result.stderr
        lines = [f"{'term':<10s}{'value':>12s}{'sigma':>10s}   (arcsec)"]
        lines += [f"{n:<10s}{v:>12.3f}{'—' if e is None else f'{e:.3f}':>10s}"
                  for n, v, e in zip(result.names, result.value, err, strict=True)]  # fmt: skip
        lines.append(
            f"stars {stats['n_stars']} (masked {int(self._masked.sum())}), "
            f"sky RMS {stats['sky_rms_arcsec']:.3f}, popn SD {stats['popn_sd_arcsec']:.3f}, "
            f"LOO RMS {stats['loo_rms_arcsec']:.3f}; "
            + ("trusted" if result.verdict.trusted else "NOT TRUSTED: "
               + "; ".join(result.verdict.reasons))
        )  # fmt: skip
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"PointingSession({Path(str(self.run.source)).name!r}, "
                f"terms={','.join(self._terms)}, masked={len(self.masked_lines)})")  # fmt: skip
