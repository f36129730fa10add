"""Compensation statistics as in the paper's Table 2.

For each readout channel, over the **measured** poses only: mean, variance,
maximum, minimum and RMS of the residual, with its unit.

The variance is the **population** variance (divide by n, numpy's
``ddof=0``). The paper does not say which it used; with n = 63 the two
differ by 1.6 %. Population variance keeps the identity
``rms² = mean² + variance`` exact, which reports and tests rely on.

:func:`compensation_table` gives three stages per channel:

- ``before``: the raw readouts (what the autocollimator showed);
- ``eta_only``: the readouts minus the η prediction of eq. 34 (the paper's
  compensation); eq. 34 has no elevation part, so for the elevation channel
  this equals ``before``;
- ``after``: the residuals of the full fit.

The problem says where its readouts and η prediction are:
``problem.info.readout_arcsec`` and ``problem.info.eta_arcsec``, arrays
aligned with the residuals (``build_problem`` fills both for grids). Without
them ``before`` falls back to the residuals at ``theta = 0`` and ``eta_only``
is left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChannelStats", "channel_stats", "compensation_table"]


@dataclass(frozen=True)
class ChannelStats:
    """Table 2 statistics of one channel's residual (population variance)."""

    mean: float
    variance: float
    max: float
    min: float
    rms: float
    unit: str
    n: int

    def to_json(self) -> dict:
        """The statistics block of fit.json: ``mean, variance, max, min, rms, unit`` (+ n).

        The variance's unit is the square of ``unit``.
        """
        return {
            "mean": self.mean,
            "variance": self.variance,
            "max": self.max,
            "min": self.min,
            "rms": self.rms,
            "unit": self.unit,
            "n": self.n,
        }


def channel_stats(values, mask=None, *, unit: str = "arcsec") -> ChannelStats:
    """Table 2 statistics of ``values`` over the entries where ``mask`` is true.

    Raises ValueError when no entry is measured.
    """
    values = np.asarray(values, dtype=np.float64)
    mask = np.ones(values.shape, bool) if mask is None else np.asarray(mask).astype(bool)
    used = values[mask]
    if used.size == 0:
        raise ValueError("channel_stats: no measured values (mask is all false)")
    return ChannelStats(
        mean=float(np.mean(used)),
        variance=float(np.var(used)),
        max=float(np.max(used)),
        min=float(np.min(used)),
        rms=float(np.sqrt(np.mean(used**2))),
        unit=unit,
        n=int(used.size),
    )


def _stages(problem, fit) -> dict[str, np.ndarray]:
    info = problem.info
    after = np.asarray(fit.residuals)
    if info.readout_arcsec is not None:
        before = np.asarray(info.readout_arcsec)
    else:
        zero = np.zeros(problem.n_params)
        before = np.asarray(problem.residuals(zero))
    stages = {"before": before}
    if info.eta_arcsec is not None and info.readout_arcsec is not None:
        stages["eta_only"] = before - np.asarray(info.eta_arcsec)
    stages["after"] = after
    return stages


def compensation_table(problem, fit) -> dict[str, dict[str, ChannelStats]]:
    """``{channel: {"before", "eta_only", "after": ChannelStats}}`` for each channel present.

    ``fit`` is a :class:`isp_jax.fitting.FitResult` of ``problem`` (its raw
    residuals are used for ``after``). See the module docstring for the stages.
    """
    channels = np.asarray(problem.channels)
    mask = np.asarray(problem.mask) > 0
    unit = problem.residual_unit
    table: dict[str, dict[str, ChannelStats]] = {}
    for channel in dict.fromkeys(channels.tolist()):
        rows = (channels == channel) & mask
        if not rows.any():
            continue
        table[channel] = {
            stage: channel_stats(values[rows], unit=unit)
            for stage, values in _stages(problem, fit).items()
        }
    return table
