"""The ``paper`` model kind: eq. 34's η plus the additive gimbal terms, on the paper setup.

Its forward model is :func:`isp_jax.models.paper_model.predict_az` and ``predict_el``
(eq. 34); it reads the paper setup's commands and fits grids only. It does not depend
on the platform's azimuth command, so it cannot be inverted for it.

Default free set: ``az_zero, az_nonorth, az_collim`` when the grid has the azimuth
channel (else ``el_zero``). The elevation channel enters only when ``el_zero`` is freed
or fixed (:data:`isp_jax.models.paper_model.PAPER_TERM_CHANNEL`).
"""

from __future__ import annotations

from isp_jax.errors import InputError
from isp_jax.kinds.base import UNIT, Forward, ModelKind, Term
from isp_jax.kinds.grid import grid_design_data, grid_problem, grid_template
from isp_jax.models.setups import load_setup
from isp_jax.units import ARCSEC

__all__ = ["PaperKind", "KIND", "PAPER_AZ_TERMS"]

PAPER_AZ_TERMS = ("az_zero", "az_nonorth", "az_collim")
SETUP = "paper"


class PaperKind(ModelKind):
    """Eq. 34: η + gimbal terms (module docstring)."""

    name = "paper"
    help = "the paper's eq. 34: eta plus the additive gimbal terms (paper setup, grids)"
    sources = ("grid",)
    grid_setups = (SETUP,)
    not_invertible = (
        "the paper model (eq. 34) does not depend on the platform's azimuth command, so "
        "it cannot be inverted for it: correct needs a kinematic model (isp-jax fit "
        "--model kinematic)"
    )

    def catalog(self, setup=None) -> tuple:
        # the paper model (JAX) is imported by the kind's work only: a pointing fit never is
        from isp_jax.models.paper_model import PAPER_TERMS

        return tuple(
            Term(name, UNIT, meaning, equation, (self.name,))
            for name, (meaning, equation) in PAPER_TERMS.items()
        )

    def forward(self, setup, free: tuple, held: tuple, mount: str = "altaz") -> Forward:
        from isp_jax.models.paper_model import predict_az, predict_el

        def base(theta, held_values, commands):
            terms = {n: theta[i] * ARCSEC for i, n in enumerate(free)}
            terms |= {n: held_values[i] * ARCSEC for i, n in enumerate(held)}
            az = predict_az(
                terms, commands["turntable_az"], commands["turntable_el"], commands["platform_el"]
            )
            return az, predict_el(terms, commands["platform_el"])

        return Forward(base)

    def paper_setup(self, setup=None):
        """The paper setup; InputError for any other."""

        found = load_setup(SETUP if setup is None else setup)
        if found.name != SETUP:
            raise InputError(f"model 'paper' (eq. 34) is the paper setup's, not {found.name!r}'s")
        return found

    def default_free(self, grid, setup=None, fixed=None, sigma_arcsec=None) -> tuple[str, ...]:
        return PAPER_AZ_TERMS if "az" in grid.channels else ("el_zero",)

    def grid_problem(self, grid, setup, free, fixed, sigma_arcsec):
        def channels(free, fixed):
            return _channels(grid, free, fixed)

        return grid_problem(
            self, grid, load_setup(SETUP), free, fixed, sigma_arcsec, channels=channels,
            default_free=lambda _: (self.default_free(grid), ()), what="the paper model (eq. 34)",
        )  # fmt: skip

    def calibration_problem(self, calibration, source):
        if source.source_kind != "grid":
            raise InputError("a paper-model calibration applies to grids, not to pointing runs")
        # terms held at 0 change nothing, except that a held term brings its channel in:
        # keep exactly the channels the model was fitted on
        fixed = {k: v for k, v in calibration.fixed.items() if v}
        if "el" in calibration.statistics.get("channels", ()):
            fixed.setdefault("el_zero", calibration.fixed.get("el_zero", 0.0))
        fixed = {k: v for k, v in fixed.items() if k not in calibration.names}
        sigma = calibration.statistics.get("sigma_arcsec")
        return self.problem(source, SETUP, calibration.names, fixed, sigma)

    def design_setup(self, setup):
        return self.paper_setup(setup)

    def design_template(self, setup, free, noise_arcsec, first, second):
        return grid_template(self, setup, free, noise_arcsec, first, second)

    def design_data(self, problem, setup, channels, first, second) -> dict:
        return grid_design_data(problem, setup, channels, first, second)


def _channels(grid, free, fixed) -> tuple[str, ...]:
    from isp_jax.models.paper_model import PAPER_TERM_CHANNEL

    wanted = {PAPER_TERM_CHANNEL[n] for n in (*free, *fixed)}
    missing = sorted(wanted - set(grid.channels))
    if missing:
        raise InputError(
            f"the grid has no readout_{missing[0]} column, but terms of that channel are "
            "free or fixed",
            path=grid.source,
        )
    return tuple(c for c in ("az", "el") if c in wanted)


KIND = PaperKind()
