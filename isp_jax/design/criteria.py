"""Design criteria as objects (D, A, E, G) and the observability indices O1 to O5.

Every criterion is a function of the information matrix ``M = JᵀJ`` of the
whitened Jacobian ``J`` (``(n_residuals, n_free)``, residuals divided by the
readout σ, so ``C = M⁻¹`` is the predicted covariance in arcsec²). ``C`` is
formed by the rule of :mod:`isp_jax.information.covariance`: column scaling
``N = diag(sqrt(diag M))``, ``M_s = N⁻¹ M N⁻¹ = V Λ Vᵀ`` (``Λ = S²``, the squared
singular values of ``J N⁻¹``), identifiable when ``sqrt(λ_min/λ_max) > RANK_RTOL``,
then ``C = N⁻¹ V Λ⁻¹ Vᵀ N⁻¹``. Each criterion is *minimised* (Atkinson, Donev &
Tobias, *Optimum Experimental Designs, with SAS*, OUP 2007, ch. 10):

- ``D``: ``-log det M / p`` (the log of the geometric mean of ``C``'s eigenvalues);
- ``A``: ``trace C``, the sum of the terms' variances;
- ``E``: ``λ_max(C) = 1/λ_min(M)``, the worst-determined direction;
- ``G``: ``max_x s(x)ᵀ C s(x)`` over the envelope, ``s(x)`` the sensitivity of the
  predicted pointing error at pose ``x`` to the terms (summed over both readout
  channels): the largest predicted error variance after compensation.

Each is a :class:`Criterion` of the registry :data:`CRITERIA` (name -> object; the
command line's ``--criterion`` choices and help), like optimistix's solvers: its
``name`` and ``help``, its formula :meth:`Criterion.of` (from ``C``, ``log det M`` and the
envelope) and the flags the exchange, the refinement and the Bayesian design ask
instead of comparing names. A non-identifiable set has the value ``inf``.
:meth:`Criterion.values` is the numpy entry (batched over a leading axis, for the
exchange); :meth:`Criterion.traced` is the same formula in ``jax.numpy`` through a
Cholesky factor (smooth, for the gradient refinement). Adding a criterion is one
subclass here and one entry of :data:`CRITERIA`.

The observability indices (:func:`observability`) follow the summary of Sun and
Hollerbach, "Observability index selection for robot
calibration", IEEE CASE 2008, for the singular values ``s_1 >= ... >= s_m`` of
the whitened Jacobian of ``n`` poses and ``m`` terms:

- ``O1`` Borm and Menq (1991): ``(s_1 s_2 ... s_m)^(1/m) / sqrt(n)``;
- ``O2`` Driels and Pathre (1990): ``s_m / s_1``, the inverse condition number
  (``condition_number`` is also reported);
- ``O3`` Nahvi, Hollerbach and Hayward (1994): ``s_m``, the minimum singular value;
- ``O4`` Nahvi and Hollerbach (1996): the noise amplification index ``s_m² / s_1``;
- ``O5`` Sun and Hollerbach (2008): ``1 / (1/s_1² + ... + 1/s_m²)`` (``1/trace C``,
  the A-optimal index).

All are to be maximised.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from isp_jax.errors import InputError
from isp_jax.information.covariance import RANK_RTOL

__all__ = ["Criterion", "DOptimal", "AOptimal", "EOptimal", "GOptimal", "CRITERIA",
           "get_criterion", "covariance", "observability"]  # fmt: skip


def covariance(info) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(C, log det M, identifiable)`` of information matrices ``(..., p, p)`` (numpy).

    The rule of :mod:`isp_jax.information.covariance` on ``M`` (module docstring);
    ``C`` is NaN where the set is not identifiable.
    """
    info = np.asarray(info, dtype=np.float64)
    diag = np.diagonal(info, axis1=-2, axis2=-1)
    norms = np.sqrt(np.where(diag > 0, diag, 1.0))
    scaled = info / (norms[..., :, None] * norms[..., None, :])
    lam, vec = np.linalg.eigh(scaled)
    ok = (lam[..., 0] > (RANK_RTOL**2) * lam[..., -1]) & np.all(diag > 0, axis=-1)
    safe = np.where(ok[..., None], lam, 1.0)
    inv_s = np.einsum("...ik,...k,...jk->...ij", vec, 1.0 / safe, vec)
    cov = inv_s / (norms[..., :, None] * norms[..., None, :])
    logdet = np.sum(np.log(safe), axis=-1) + 2.0 * np.sum(np.log(norms), axis=-1)
    cov = np.where(ok[..., None, None], cov, np.nan)
    return cov, np.where(ok, logdet, -np.inf), ok


@dataclass(frozen=True)
class Criterion(ABC):
    """A design criterion: a function of the information matrix ``M``, to be minimised.

    A subclass sets ``name`` and ``help`` and writes :meth:`of`; the flags below default
    to what a plain criterion needs.
    """

    name: ClassVar[str]
    help: ClassVar[str]
    #: its value needs the envelope's sensitivities ``s(x)`` (``sens``)
    needs_envelope: ClassVar[bool] = False
    #: its value is a logarithm already (the refinement minimises the others' logarithm)
    is_log: ClassVar[bool] = False
    #: a cheaper criterion that ranks the exchange's swaps, of which only the best few are
    #: evaluated by this one (None: every swap is evaluated)
    screen: ClassVar[Criterion | None] = None
    #: with a prior, the exchange averages it over the prior's draws by rank updates
    #: (:meth:`of_update`); otherwise it takes the criterion of the mean information
    averaged_over_prior: ClassVar[bool] = False

    @abstractmethod
    def of(self, cov, logdet, sens, xp):
        """The value from ``C`` ``(..., p, p)``, ``log det M`` ``(...)`` and ``sens``, in the
        array module ``xp`` (numpy or ``jax.numpy``)."""

    def of_smooth(self, cov, logdet, sens, sharpness: float):
        """:meth:`of` in ``jax.numpy`` with any maximum made smooth (the refinement's)."""
        return self.of(cov, logdet, sens, jnp)

    def of_update(self, update):
        """The value after each swap of a rank update (:class:`isp_jax.design.bayesian.
        Swapped`: ``log_det()``, ``trace_inverse()`` and ``p`` of the updated ``M``)."""
        raise NotImplementedError(f"the {self.name} criterion is not averaged over a prior")

    def values(self, info, sens=None) -> np.ndarray:
        """The criterion of information matrices ``(..., p, p)``; ``inf`` if singular.

        ``sens`` (``(n_eval, n_channels, p)``, arcsec of pointing error per arcsec of
        each term) is the envelope of a criterion that ``needs_envelope``.
        """
        cov, logdet, ok = covariance(info)
        with np.errstate(invalid="ignore"):
            out = self.of(np.nan_to_num(cov), logdet, sens, np)
        return np.where(ok, out, np.inf)

    def traced(self, info, sens=None, *, smooth: float | None = None):
        """:meth:`values` in ``jax.numpy`` for one ``(p, p)`` matrix, differentiable.

        ``C`` comes from the Cholesky factor of the scaled ``M`` (no eigenvectors,
        so the gradient stays finite at repeated eigenvalues); ``smooth`` replaces
        a maximum by a log-sum-exp of that sharpness (relative to the maximum).
        """
        norms = jnp.sqrt(jnp.diagonal(info))
        scaled = info / jnp.outer(norms, norms)
        chol = jnp.linalg.cholesky(scaled)
        eye = jnp.eye(info.shape[-1], dtype=info.dtype)
        inv_l = jsl.solve_triangular(chol, eye, lower=True)
        cov = (inv_l.T @ inv_l) / jnp.outer(norms, norms)
        logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol))) + 2.0 * jnp.sum(jnp.log(norms))
        if smooth is not None:
            return self.of_smooth(cov, logdet, sens, smooth)
        return self.of(cov, logdet, sens, jnp)

    def log_traced(self, info, sens=None, *, smooth: float | None = None):
        """The logarithm of :meth:`traced` (itself where it ``is_log``): the refinement's
        objective, of one scale whatever the criterion."""
        value = self.traced(info, sens, smooth=smooth)
        return value if self.is_log else jnp.log(value)


@dataclass(frozen=True)
class DOptimal(Criterion):
    """``-log det M / p``: the log of the geometric mean of ``C``'s eigenvalues."""

    name = "D"
    help = "D-optimal: minimise det C (the volume of the confidence ellipsoid)"
    is_log = True
    averaged_over_prior = True

    def of(self, cov, logdet, sens, xp):
        return -logdet / cov.shape[-1]

    def of_update(self, update):
        return -update.log_det() / update.p


@dataclass(frozen=True)
class AOptimal(Criterion):
    """``trace C``: the sum of the terms' variances."""

    name = "A"
    help = "A-optimal: minimise trace C (the sum of the terms' variances)"
    averaged_over_prior = True

    def of(self, cov, logdet, sens, xp):
        return xp.trace(cov, axis1=-2, axis2=-1)

    def of_update(self, update):
        return update.trace_inverse()


@dataclass(frozen=True)
class EOptimal(Criterion):
    """``λ_max(C) = 1/λ_min(M)``: the worst-determined direction."""

    name = "E"
    help = "E-optimal: minimise the largest eigenvalue of C (the worst direction)"

    def of(self, cov, logdet, sens, xp):
        return xp.linalg.eigvalsh(cov)[..., -1]


@dataclass(frozen=True)
class GOptimal(Criterion):
    """``max_x s(x)ᵀ C s(x)`` over the envelope: the largest predicted error variance.

    Costly (every envelope pose for every swap), so the exchange screens its swaps by D:
    Kiefer and Wolfowitz's equivalence theorem makes D- and G-optimal approximate
    designs coincide, so D ranks G's contenders well.
    """

    name = "G"
    help = ("G-optimal: minimise the largest predicted pointing error over the envelope "
            "after compensation")  # fmt: skip
    needs_envelope = True
    screen = DOptimal()

    def of(self, cov, logdet, sens, xp):
        if sens is None:
            raise ValueError("the G criterion needs the sensitivities of the envelope's poses")
        return xp.max(pose_variances(sens, cov, xp), axis=-1)

    def of_smooth(self, cov, logdet, sens, sharpness: float):
        var = pose_variances(sens, cov, jnp)
        top = jnp.max(var)
        return top * (1.0 + jnp.log(jnp.sum(jnp.exp(sharpness * (var / top - 1.0)))) / sharpness)


def pose_variances(sens, cov, xp):
    """``Σ_c s_c(x) C s_c(x)ᵀ`` per envelope pose ``x``: ``(..., n_eval)`` (two matmuls)."""
    flat = sens.reshape(-1, sens.shape[-1])
    both = xp.sum((flat @ cov) * flat, axis=-1)
    return both.reshape(*both.shape[:-1], sens.shape[0], sens.shape[1]).sum(axis=-1)


#: criterion name -> criterion (the command line's --criterion choices and help)
CRITERIA: dict[str, Criterion] = {c.name: c for c in (DOptimal(), AOptimal(), EOptimal(),
                                                       GOptimal())}  # fmt: skip


def get_criterion(criterion: str | Criterion) -> Criterion:
    """The registered criterion of a name (case-insensitive) or a :class:`Criterion`;
    InputError otherwise."""
    if isinstance(criterion, Criterion):
        return criterion
    key = str(criterion).strip().upper()
    if key not in CRITERIA:
        raise InputError(f"criterion {criterion!r} is not one of {', '.join(CRITERIA)}")
    return CRITERIA[key]


def observability(jac, n_poses: int) -> dict[str, float]:
    """The indices O1 to O5 (module docstring) of a whitened Jacobian ``(n_residuals, m)``.

    ``n_poses`` is O1's ``n``; singular values are those of the whitened Jacobian
    itself (every term in arcsec, so no further scaling). A rank-deficient
    Jacobian gives 0 for O1 to O5 and an infinite condition number.
    """
    s = np.linalg.svd(np.asarray(jac, dtype=np.float64), compute_uv=False)
    m = int(np.asarray(jac).shape[1])
    if s.size < m or s[-1] <= RANK_RTOL * s[0]:
        zero = dict.fromkeys(("O1", "O2", "O3", "O4", "O5"), 0.0)
        return zero | {"condition_number": float("inf")}
    return {
        "O1": float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses)),
        "O2": float(s[-1] / s[0]),
        "O3": float(s[-1]),
        "O4": float(s[-1] ** 2 / s[0]),
        "O5": float(1.0 / np.sum(1.0 / s**2)),
        "condition_number": float(s[0] / s[-1]),
    }
