"""What a design needs of a model: the whitened Jacobian rows of any pose, and the envelope.

A :class:`DesignModel` wraps the :class:`~isp_jax.problem.Problem` that the model
kind makes of the candidate poses (``ModelKind.design_template``: a grid whose
readouts are the model's own prediction at zero errors, or a star list for
TPOINT), and re-evaluates its residual function at any poses of the setup's
two envelope commands through the one Jacobian of
:func:`isp_jax.information.jacobian.traced_jacobian`: so the design's covariance is
the fit's. :meth:`DesignModel.rows` gives, per pose, the ``(n_channels, n_free)``
Jacobian of the readouts divided by the readout σ; it is traceable and
differentiable in the pose angles (the gradient refinement).

A mirror read by an autocollimator is visible only while the ideal readout
stays within ``MAX_READOUT_DEG`` (the reader's limit, :mod:`isp_jax.data`):
:meth:`DesignModel.visible` is that constraint, part of the envelope.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.data import MAX_READOUT_DEG
from isp_jax.errors import InputError
from isp_jax.information.jacobian import traced_jacobian
from isp_jax.kinds import get_kind
from isp_jax.models import chain
from isp_jax.models.setups import Setup
from isp_jax.runtime.caches import bounded_cache
from isp_jax.units import DEG

__all__ = ["Envelope", "parse_envelope", "default_envelope", "DesignModel", "design_model",
           "THETA_BATCH"]  # fmt: skip

#: truths of the prior evaluated in one vmapped call (:meth:`DesignModel.numpy_rows_at`)
THETA_BATCH = 32


@dataclass(frozen=True)
class Envelope:
    """The box of the two envelope commands, degrees: ``first`` and ``second`` ``(lo, hi)``."""

    first_deg: tuple[float, float]
    second_deg: tuple[float, float]

    @property
    def lo_rad(self) -> np.ndarray:
        return np.deg2rad([self.first_deg[0], self.second_deg[0]])

    @property
    def hi_rad(self) -> np.ndarray:
        return np.deg2rad([self.first_deg[1], self.second_deg[1]])

    def text(self) -> str:
        (a, b), (c, d) = self.first_deg, self.second_deg
        return f"{a:g}:{b:g},{c:g}:{d:g}"


def default_envelope(setup: Setup) -> Envelope:
    """The joints' ranges of the two envelope commands (azimuth-like first clipped to ±180°)."""
    ranges = [setup.joint_of(c).range_deg for c in setup.envelope]
    first = (max(ranges[0][0], -180.0), min(ranges[0][1], 180.0))
    return Envelope(first, tuple(ranges[1]))


def _pair(part: str, name: str, spec: str) -> tuple[float, float]:
    fields = part.split(":")
    try:
        lo, hi = (float(f) for f in fields)
    except ValueError:
        raise InputError(f"envelope {spec!r}: {name} must be LO:HI in degrees") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(f"envelope {spec!r}: {name} needs finite LO < HI (degrees)")
    return lo, hi


def parse_envelope(spec: str | None, setup: Setup) -> Envelope:
    """``"AZ0:AZ1,EL0:EL1"`` (degrees) -> :class:`Envelope`, inside the joints' ranges."""
    if spec is None:
        return default_envelope(setup)
    parts = str(spec).split(",")
    if len(parts) != 2:
        raise InputError(f"envelope {spec!r}: expected AZ0:AZ1,EL0:EL1 (degrees)")
    env = Envelope(*(_pair(p, c, spec) for p, c in zip(parts, setup.envelope, strict=True)))
    for (lo, hi), command in zip((env.first_deg, env.second_deg), setup.envelope, strict=True):
        r = setup.joint_of(command).range_deg
        if lo < r[0] or hi > r[1]:
            raise InputError(
                f"envelope {spec!r}: {command} {lo:g}:{hi:g} leaves the joint's range "
                f"{r[0]:g}:{r[1]:g} deg"
            )
    return env


@dataclass(frozen=True, eq=False)
class DesignModel:
    """The model's Jacobian rows at any poses (module docstring).

    Attributes:
        setup: the kinematic setup (``altaz`` for TPOINT).
        model: the model kind's name (:data:`isp_jax.kinds.KINDS`).
        names: the free terms.
        noise_arcsec: the readout σ (each channel).
        channels: the readout channels the residuals use.
        problem: the template problem (candidate poses).
    """

    setup: Setup
    model: str
    names: tuple[str, ...]
    noise_arcsec: float
    channels: tuple[str, ...]
    problem: object

    def _data(self, first, second):
        n = first.shape[0]
        kind = get_kind(self.model)
        data = kind.design_data(self.problem, self.setup, self.channels, first, second)
        size = n * len(self.channels)
        data["mask"] = jnp.ones(size)
        data["sigma"] = jnp.full(size, self.noise_arcsec)
        return data

    def rows(self, first, second):
        """``(n, n_channels, n_free)``: d(readout/σ)/d(term) at poses ``first, second`` (rad).

        Traceable; differentiable in the angles. The sign (observed minus model)
        does not matter to any criterion.
        """
        return self.rows_at(self.problem.theta0, first, second)

    def rows_at(self, theta, first, second):
        """:meth:`rows` at the error terms ``theta`` (arcsec, ``(n_free,)``) instead of zero."""
        first, second = jnp.broadcast_arrays(jnp.asarray(first), jnp.asarray(second))
        data = self._data(first, second)
        jac = _jac(self.problem.residual_fn)(theta, data, data["mask"])
        k = len(self.channels)
        return jnp.transpose(jac.reshape(k, first.shape[0], len(self.names)), (1, 0, 2))

    def readout_excess_deg(self, first, second, margin_deg: float = 0.0):
        """How far the ideal readout leaves the autocollimator's field, degrees (0 inside).

        ``margin_deg`` shrinks the field (the refinement aims a little inside it).

        Zero everywhere for a line of sight (TPOINT, alt-az): the stars are anywhere.
        """
        if self.setup.target != "mirror":
            return jnp.zeros(jnp.broadcast_shapes(jnp.shape(first), jnp.shape(second)))
        az, el = chain.readout(self.setup, {}, self.setup.pose_commands(first, second))
        worst = jnp.maximum(jnp.abs(az), jnp.abs(el)) / DEG
        return jnp.maximum(worst - (MAX_READOUT_DEG - margin_deg), 0.0)

    def visible(self, first, second) -> np.ndarray:
        """True where the pose can be measured (``readout_excess_deg == 0``)."""
        return np.asarray(_excess(self)(jnp.asarray(first), jnp.asarray(second))) <= 0.0

    def numpy_rows(self, first, second) -> np.ndarray:
        """:meth:`rows` as numpy (jitted once per model and :func:`pose_bucket` of poses)."""
        first, second, n = _padded_poses(first, second)
        return np.asarray(_rows(self)(first, second, self.noise_arcsec))[:n]

    def numpy_rows_at(self, thetas, first, second) -> np.ndarray:
        """:meth:`rows_at` of every truth of ``thetas`` (``(S, n_free)``): ``(S, n, c, p)``
        as numpy, vmapped over batches of :data:`THETA_BATCH` truths (one compile per
        :func:`pose_bucket` of poses)."""
        first, second, n = _padded_poses(first, second)
        thetas = np.asarray(thetas, dtype=np.float64).reshape(-1, len(self.names))
        out = []
        for start in range(0, len(thetas), THETA_BATCH):
            batch = thetas[start : start + THETA_BATCH]
            padded = np.concatenate([batch, np.repeat(batch[-1:], THETA_BATCH - len(batch), 0)])
            rows = np.asarray(_rows_at(self)(jnp.asarray(padded), first, second, self.noise_arcsec))
            out.append(rows[: len(batch), :n])
        return np.concatenate(out)


def pose_bucket(n: int) -> int:
    """The number of poses the numpy rows are computed for: ``n`` rounded up to a power of
    two, at least 16, so that designs, baselines and candidate sets of other sizes reuse
    one compiled program (each pose's rows are its own: the padding changes none)."""
    return max(16, 1 << (int(n) - 1).bit_length())


def _padded_poses(first, second):
    """``first, second`` (rad) broadcast and padded to :func:`pose_bucket` poses by
    repeating the last one; the padded arrays and the number of real poses."""
    first, second = np.broadcast_arrays(
        np.atleast_1d(np.asarray(first, dtype=np.float64)),
        np.atleast_1d(np.asarray(second, dtype=np.float64)),
    )
    n = first.shape[0]
    if n:  # (no poses: nothing to repeat)
        first, second = (np.pad(x, (0, pose_bucket(n) - n), mode="edge") for x in (first, second))
    return jnp.asarray(first), jnp.asarray(second), n


@bounded_cache(64)
def _jac(residual_fn):
    return traced_jacobian(residual_fn)


# The readout σ is an argument of the numpy rows' programs, not a constant in them: designs
# of any noise share one program (the same numbers).
@bounded_cache(64)
def _rows(dm: DesignModel):
    return jax.jit(lambda first, second, noise: replace(dm, noise_arcsec=noise).rows(first, second))


@bounded_cache(64)
def _rows_at(dm: DesignModel):
    def rows_at(theta, first, second, noise):
        return replace(dm, noise_arcsec=noise).rows_at(theta, first, second)

    return jax.jit(jax.vmap(rows_at, in_axes=(0, None, None, None)))


@bounded_cache(64)
def _excess(dm: DesignModel):
    return jax.jit(dm.readout_excess_deg)


def design_model(setup, model: str, free, noise_arcsec: float, first, second) -> DesignModel:
    """The :class:`DesignModel` of ``model`` on ``setup`` with the template poses given (rad).

    ``free=None`` is the model's default free set, chosen on the template poses
    (:func:`isp_jax.build.default_free`; TPOINT: its eight standard terms).
    """
    kind = get_kind(model)
    if not (isinstance(noise_arcsec, int | float) and math.isfinite(noise_arcsec)):
        raise InputError(f"noise_arcsec={noise_arcsec!r} must be a positive number (arcsec)")
    if noise_arcsec <= 0:
        raise InputError(f"noise_arcsec={noise_arcsec!r} must be positive (arcsec)")
    setup = kind.design_setup(setup)
    first, second = (np.asarray(x, dtype=np.float64) for x in (first, second))
    problem = kind.design_template(setup, free, float(noise_arcsec), first, second)
    channels = tuple(dict.fromkeys(str(c) for c in problem.channels))
    return DesignModel(setup, model, tuple(problem.names), float(noise_arcsec), channels, problem)
