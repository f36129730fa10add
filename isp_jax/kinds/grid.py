"""The residual layout of a measured grid, shared by the kinds that fit grids.

Residuals are observed minus model, in arcseconds, channel ``az`` for every pose then
channel ``el`` for every pose (the channels the grid has and the model predicts); not
measured (NaN) readouts have mask 0. Azimuth residuals are wrapped into [-180°, 180°).
Each channel has its own σ (default 1 arcsec), or each pose its own: the grid's σ
columns, and the mean of ``k`` repeated readings is weighted as ``k`` readings
(:mod:`isp_jax.data`); their scatter is the pure error of ``info.pure_error``, which
the lack-of-fit test uses (:mod:`isp_jax.fitting.lack_of_fit`).

Free and fixed terms (``free=``, ``fixed=``, by catalog name): ``theta`` holds the free
terms (arcsec); a ``fixed`` term is held at its given value (arcsec, ``data["held"]``);
every other term of the model is held at 0. ``Problem.fixed`` lists every term that is
not free.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.modfile import MAX_TERM_ARCSEC
from isp_jax.kinds.base import as_float
from isp_jax.problem import Problem, ProblemInfo
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.units import ARCSEC

__all__ = ["grid_problem", "as_names", "sigmas", "grid_data", "grid_commands", "grid_directions",
           "grid_template", "grid_design_data", "PAPER_MODEL_COMMANDS"]  # fmt: skip

#: the commands the paper model (eq. 34) reads: the paper setup's
PAPER_MODEL_COMMANDS = ("turntable_az", "turntable_el", "platform_az", "platform_el")


def as_names(value, what: str) -> tuple[str, ...]:
    """Names from a sequence or one comma-separated string; InputError on duplicates."""
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise InputError(f"{what}: term names (a list of strings, or one comma-separated "
                         f"string), not {value!r}")  # fmt: skip
    names = tuple(value)
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise InputError(f"{what}: terms named more than once: {dupes}")
    return names


def check_known(names, valid, what: str, model: str) -> None:
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise InputError(
            f"{what}: unknown terms {unknown} for model {model!r}; valid: {', '.join(valid)}"
        )


def fixed_values(fixed, valid, model) -> dict[str, float]:
    """``fixed`` (name -> arcsec) checked: known names, finite angles within bounds."""

    if fixed is None:
        return {}
    if not isinstance(fixed, Mapping):
        raise InputError("fixed must map term names to values in arcsec")
    check_known(list(fixed), valid, "fixed", model)
    out = {}
    for name, value in fixed.items():
        try:
            if isinstance(value, str | bytes | bool):  # float("1") would read a string
                raise TypeError(value)
            value = float(value)
        except (TypeError, ValueError):
            raise InputError(f"fixed[{name!r}] = {value!r} is not a number (arcsec)") from None
        if not np.isfinite(value) or abs(value) > MAX_TERM_ARCSEC:
            raise InputError(f"fixed[{name!r}] = {value!r} is not a finite angle within "
                             f"+-{MAX_TERM_ARCSEC:g} arcsec")  # fmt: skip
        out[name] = value
    return out


def sigmas(sigma_arcsec, channels) -> dict[str, float]:
    """The σ of each channel (arcsec) from one number or ``{"az": .., "el": ..}``."""
    if sigma_arcsec is None:
        sigma = dict.fromkeys(channels, 1.0)
    elif isinstance(sigma_arcsec, Mapping):
        unknown = sorted(set(sigma_arcsec) - {"az", "el"})
        if unknown:
            raise InputError(f"sigma_arcsec: unknown channels {unknown}; use 'az' and 'el'")
        sigma = {c: as_float(sigma_arcsec.get(c, 1.0)) for c in channels}
    else:
        sigma = dict.fromkeys(channels, as_float(sigma_arcsec))
    bad = {c: s for c, s in sigma.items() if not (np.isfinite(s) and s > 0)}
    if bad:
        raise InputError(f"sigma_arcsec must be positive and finite (arcsec), got {bad}")
    return sigma


def grid_commands(grid, wanted: tuple[str, ...], what: str) -> dict[str, np.ndarray]:
    """The grid's commands, checked against those the model needs (``wanted``)."""
    if set(grid.commands) != set(wanted):
        raise InputError(
            f"the grid's commands ({', '.join(grid.commands)}) are not those of {what} "
            f"({', '.join(wanted)}): read the grid with the setup it was measured on",
            path=grid.source,
        )
    return {c: grid.commands[c] for c in wanted}


def grid_directions(grid, setup) -> dict[str, np.ndarray]:
    """The directions of motion (``<command>_dir``) of the setup's joints with backlash that
    the grid gives (:attr:`isp_jax.data.Grid.directions`)."""
    wanted = getattr(setup, "direction_commands", ())
    return {k: v for k, v in grid.directions.items() if k in wanted}


def pose_sigmas(grid, channel: str, sigma_arcsec: float) -> np.ndarray:
    """Each pose's σ of ``channel`` (arcsec): the grid's σ column, else ``sigma_arcsec``
    over the square root of the readings averaged into the pose (1 where none)."""
    column = getattr(grid, "sigma", lambda c: None)(channel)
    if column is not None:
        return np.where(np.isnan(column), 1.0, column / ARCSEC)
    repeats = getattr(grid, "repeats", None)
    if repeats is None or channel not in repeats.count:
        return np.full(grid.n_poses, sigma_arcsec)
    return sigma_arcsec / np.sqrt(np.maximum(repeats.count[channel], 1))


def pure_error(grid, channels, sigma) -> dict | None:
    """The repeated readings' scatter about their poses' means in the fit's units of σ:
    ``{"chi2", "dof", "noise_arcsec"}`` (``noise_arcsec``: the readout noise it estimates,
    or, with σ columns, ``None``), or None when no pose was read twice."""
    repeats = getattr(grid, "repeats", None)
    if repeats is None:
        return None
    chi2, dof, raw = 0.0, 0, 0.0
    for c in channels:
        part, n = repeats.pure_error(c, sigma[c] * ARCSEC)
        chi2, dof = chi2 + part, dof + n
        raw += 0.0 if repeats.weighted else float(np.sum(repeats.within.get(c, 0.0)))
    if dof == 0:
        return None
    noise = None if repeats.weighted else float(np.sqrt(raw / dof)) / ARCSEC
    counts = [repeats.count[c] for c in channels if c in repeats.count]
    poses = int(np.sum(np.any(np.stack(counts) > 1, axis=0)))
    return {"chi2": chi2, "dof": dof, "noise_arcsec": noise, "n_repeated_poses": poses}


def grid_data(grid, channels, sigma, held_values, commands) -> dict:
    """The ``data`` of a grid problem: commands, held values, readouts, mask and σ."""
    data = {"commands": commands, "held": np.asarray(held_values, dtype=np.float64)}
    masks, sig = [], []
    for c in channels:
        value = grid.readout(c)
        data[f"readout_{c}"] = np.where(np.isnan(value), 0.0, value)
        masks.append(grid.mask(c).astype(np.float64))
        sig.append(pose_sigmas(grid, c, sigma[c]))
    data["mask"] = np.concatenate(masks)
    data["sigma"] = np.concatenate(sig)
    return data


@bounded_cache(1)
def _eta_program():
    """η (eq. 34) as one small compiled program (instead of five eager operations)."""
    from isp_jax.models.eta import eta  # JAX: a grid's work only, never a pointing run's

    return small_program_jit(eta)


def _eta_rows(grid, channels) -> np.ndarray | None:
    """The η prediction (eq. 34) of each residual for a counter-rotated paper-setup grid."""

    cmd = grid.commands
    if set(cmd) != set(PAPER_MODEL_COMMANDS):
        return None
    from isp_jax.models.paper_model import AZ_SIGN

    tt_az, tt_el = cmd["turntable_az"], cmd["turntable_el"]
    eta_az = AZ_SIGN * np.asarray(_eta_program()(tt_az, tt_el)) / ARCSEC
    return np.concatenate([eta_az if c == "az" else np.zeros(grid.n_poses) for c in channels])


def _info(grid, channels, setup, sigma, data, **more) -> ProblemInfo:
    readouts = np.concatenate([data[f"readout_{c}"] for c in channels]) / ARCSEC
    eta_rows = _eta_rows(grid, channels)
    return ProblemInfo(
        source=grid.source,
        setup=setup.name,
        setup_definition=setup.to_dict(),
        sigma_arcsec=dict(sigma),
        pose_index=np.tile(np.arange(grid.n_poses), len(channels)),
        lines=np.asarray(grid.lines),
        readout_arcsec=readouts * data["mask"],
        eta_arcsec=None if eta_rows is None else eta_rows * data["mask"],
        **more,
    )


def grid_problem(
    kind,
    grid,
    setup,
    free,
    fixed,
    sigma_arcsec,
    *,
    channels: Callable[[tuple, dict], tuple[str, ...]],
    default_free: Callable[[dict], tuple[tuple[str, ...], tuple]],
    what: str,
) -> Problem:
    """The :class:`Problem` of ``grid`` under ``kind`` on ``setup`` (module docstring).

    ``channels(free, fixed)`` gives the channels the structure uses, ``default_free(fixed)``
    the default free set and the candidates it dropped (``info.dropped_terms``), ``what``
    names the model in the commands' error message.
    """
    if grid.n_used == 0:
        raise InputError("no readout was measured (every readout cell is empty): nothing to fit",
                         path=grid.source)  # fmt: skip
    valid = kind.term_names(setup)
    fixed = fixed_values(fixed, valid, kind.name)
    is_default, dropped = free is None, ()
    if is_default:
        free, dropped = default_free(fixed)
    free = as_names(free, "free")
    check_known(free, valid, "free", kind.name)
    both = sorted(set(free) & set(fixed))
    if both:
        raise InputError(f"terms both free and fixed: {both}")
    used = channels(free, fixed)
    fn = kind.grid_residual_fn(setup, free, tuple(fixed), used)
    commands = grid_commands(grid, kind.commands(setup), what) | grid_directions(grid, setup)
    sigma = sigmas(sigma_arcsec, used)
    data = grid_data(grid, used, sigma, list(fixed.values()), commands)
    n_used = int(np.sum(data["mask"]))
    if n_used < len(free):
        raise InputError(
            f"{n_used} usable readouts for {len(free)} free terms ({', '.join(free)}): "
            "measure more poses or free fewer terms",
            path=grid.source,
        )
    info = _info(
        grid, used, setup, sigma, data,
        default_free=is_default,
        units=dict.fromkeys(valid, "arcsec"),
        dropped_terms=tuple(d.to_json() for d in dropped),
        pure_error=pure_error(grid, used, sigma),
        sigma_from_grid=any(grid.sigma(c) is not None for c in used),
    )  # fmt: skip
    return Problem(
        names=free,
        units=("arcsec",) * len(free),
        residual_fn=fn,
        data=data,
        channels=np.repeat(np.array(used), grid.n_poses),
        theta0=np.zeros(len(free), dtype=np.float64),
        model=kind.name,
        fixed={n: fixed.get(n, 0.0) for n in valid if n not in free},
        info=info,
    )


# ------------------------------------------------------------------ designs


def grid_template(kind, setup, free, noise_arcsec: float, first, second) -> Problem:
    """The Problem of candidate poses ``(first, second)`` (rad): readouts the ideal ones."""
    from isp_jax.io.grid import Grid  # lazy: the grid type, loaded with a grid's work
    from isp_jax.models import chain

    az, el = (np.asarray(x) for x in chain.readout(setup, {}, setup.pose_commands(first, second)))
    grid = Grid.from_poses(setup, first, second, readout_az=az, readout_el=el, source="design")
    return kind.problem(grid, setup, free, None, noise_arcsec)


def grid_design_data(problem, setup, channels, first, second) -> dict:
    """``problem.data`` at the poses ``(first, second)``, the readouts zero (the Jacobian
    does not depend on them)."""
    import jax.numpy as jnp

    data = dict(problem.data)
    commands = setup.pose_commands(first, second)
    data["commands"] = {k: commands[k] for k in problem.data["commands"]}
    for c in channels:
        data[f"readout_{c}"] = jnp.zeros(first.shape[0])
    return data
