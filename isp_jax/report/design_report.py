"""The result folder of ``isp-jax design``: the plan, its predictions, a report.

:func:`render_design` writes into a (staged, empty) folder
(:meth:`isp_jax.workflows.design.DesignResult.write` stages it):

- ``design.csv``: the poses in the grid CSV format of the setup, readout columns
  empty (:func:`isp_jax.data.write_grid`); for TPOINT the mount positions of the
  stars to observe (``az_deg, el_deg``); rows in the measurement order of
  :func:`isp_jax.design.robust.slew_order`, numbered in an ``order`` column (the grid
  reader accepts it), angles at the plan's resolution (``--resolution-deg``, else
  1e-6 deg);
- ``baseline_<name>.csv``: the baselines' poses in the same layout;
- ``design.json``: :meth:`isp_jax.design.plan.Design.to_json`;
- ``design_poses.png``: the poses over the envelope (its readable part shaded by
  the candidates), with the uniform and the paper's poses for comparison;
- ``design_stderr.png``: each term's predicted standard error, plan against baselines;
- ``report.md`` and ``report.html`` (figures embedded).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.data import Grid
from isp_jax.design.robust import slew_order
from isp_jax.outputs import atomic_write_json, atomic_write_text
from isp_jax.report.html import markdown_to_html
from isp_jax.report.plot_common import command_label, new_figure, save_png

__all__ = ["render_design", "plot_design_poses", "plot_design_stderr", "render_design_markdown"]


def plot_design_poses(d, path, candidates=None) -> Path:
    """The plan's poses (degrees) over the envelope, with the baselines' poses."""
    from matplotlib.patches import Rectangle

    fig = new_figure(6.4, 4.8)
    ax = fig.add_subplot()
    if candidates is not None:
        ax.scatter(*np.degrees(candidates), s=4, c="0.85", label="readable envelope (candidates)")
    styles = {
        "paper_grid": {"marker": "x", "c": "tab:gray"},
        "uniform": {"marker": "o", "facecolors": "none", "edgecolors": "tab:blue"},
    }
    for key, style in styles.items():
        ev = d.baselines.get(key)
        if ev is not None:
            ax.scatter(
                np.degrees(ev.first_rad),
                np.degrees(ev.second_rad),
                s=22,
                **style,
                label=f"{key} ({ev.n_poses} poses)",
            )
    if d.given_first_rad.size:
        ax.scatter(
            np.degrees(d.given_first_rad),
            np.degrees(d.given_second_rad),
            marker="s",
            s=18,
            c="tab:green",
            label=f"given ({d.given_first_rad.size})",
        )
    ax.scatter(
        np.degrees(d.first_rad),
        np.degrees(d.second_rad),
        s=36,
        c="tab:red",
        label=f"design, {d.criterion}-optimal ({d.result.n_poses} poses)",
    )
    (a, b), (c, e) = d.envelope.first_deg, d.envelope.second_deg
    ax.add_patch(Rectangle((a, c), b - a, e - c, fill=False, ls="--", ec="k", lw=0.8))
    first, second = d.dm.setup.envelope
    ax.set_xlabel(command_label(first, d.dm.setup.name))
    ax.set_ylabel(command_label(second, d.dm.setup.name))
    ax.set_title(f"{d.dm.model} model on setup {d.dm.setup.name}: planned poses")
    ax.legend(fontsize=7, loc="best")
    return save_png(fig, path)


def plot_design_stderr(d, path) -> Path:
    """Each term's predicted standard error (arcsec): the plan against the baselines."""
    names = list(d.names)
    sets = [("design", d.result)] + [(k, v) for k, v in d.baselines.items() if v is not None]
    fig = new_figure(max(6.0, 0.8 * len(names)), 4.0)
    ax = fig.add_subplot()
    width = 0.8 / len(sets)
    for i, (label, ev) in enumerate(sets):
        y = [ev.stderr_arcsec[n] for n in names]
        ax.bar(np.arange(len(names)) + i * width, y, width, label=f"{label} ({ev.n_poses})")
    ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names, rotation=40, ha="right")
    ax.set_ylabel(f"predicted standard error (arcsec), noise {d.dm.noise_arcsec:g} arcsec")
    ax.legend(fontsize=8)
    return save_png(fig, path)


def _fmt(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.4g}"


def render_design_markdown(d, figures: dict[str, str]) -> str:
    """The report's Markdown."""
    js = d.to_json()
    sets = [("design", d.result)] + [(k, v) for k, v in d.baselines.items() if v is not None]
    lines = [
        f"# Calibration design: {d.criterion}-optimal, {d.result.n_poses} poses",
        "",
        f"- model `{d.dm.model}` on setup `{d.dm.setup.name}`; free terms: "
        + ", ".join(f"`{n}`" for n in d.names),
        f"- envelope ({', '.join(d.dm.setup.envelope)}): {d.envelope.text()} deg; readout noise "
        f"{d.dm.noise_arcsec:g} arcsec per channel; minimum spacing {d.min_spacing_deg:g} deg",
        f"- {d.n_candidates} candidate poses; exchange then gradient refinement "
        f"({'improved' if d.refined else 'no improvement, exchange kept'})",
        f"- poses already measured: {js['n_given']}",
        "",
        "Predicted standard errors (arcsec) by the fit's covariance rule, s² = 1:",
        "",
        "| term | " + " | ".join(f"{k} ({v.n_poses})" for k, v in sets) + " |",
        "|---|" + "---|" * len(sets),
    ]
    for n in d.names:
        lines.append(f"| `{n}` | " + " | ".join(_fmt(v.stderr_arcsec[n]) for _, v in sets) + " |")
    lines.append(
        "| largest predicted error over the envelope | "
        + " | ".join(_fmt(v.max_error_arcsec) for _, v in sets)
        + " |"
    )
    lines += [
        "",
        "Observability indices (larger is better):",
        "",
        "| index | " + " | ".join(k for k, _ in sets) + " |",
        "|---|" + "---|" * len(sets),
    ]
    for key in ("O1", "O2", "O3", "O4", "O5", "condition_number"):
        lines.append(f"| {key} | " + " | ".join(_fmt(v.observability[key]) for _, v in sets) + " |")
    lines += [""] + [f"![{k}]({v})" for k, v in figures.items()] + [""]
    if d.baselines.get("paper_grid") is None:
        lines.append("The paper's 63 poses do not lie in this envelope: no paper baseline.")
    return "\n".join(lines) + "\n"


def _decimals(d) -> int:
    res = None if d.constraints is None else d.constraints.resolution_deg
    if res is None:
        return 6
    return next(k for k in range(11) if abs(res * 10**k - round(res * 10**k)) < 1e-9 or k == 10)


def write_poses(path, d, first, second, comments) -> Path:
    """A pose set as the setup's grid CSV, empty readouts, in slewing order with ``order``."""
    order = slew_order(d.dm.setup, first, second)
    first, second = np.asarray(first)[order], np.asarray(second)[order]
    nan = np.full(first.size, np.nan)
    grid = Grid.from_poses(d.dm.setup, first, second, readout_az=nan, readout_el=nan,
                           source="design")  # fmt: skip
    columns = [c for c in grid.commands if d.dm.setup.joint_of(c).default is None]
    k = _decimals(d)
    lines = [f"# {c}" for c in comments]
    head = [f"{c}_deg" for c in columns] + ["readout_az_arcsec", "readout_el_arcsec", "order"]
    lines.append(",".join(head))
    for i in range(first.size):
        cells = [f"{np.degrees(grid.commands[c][i]):.{k}f}" for c in columns]
        lines.append(",".join([*cells, "", "", str(i + 1)]))
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)


def render_design(d, folder, *, candidates=None) -> None:
    """Write the files (module docstring) of the plan ``d`` into ``folder``."""
    folder = Path(folder)
    comments = (
        f"calibration design: {d.criterion}-optimal, {d.result.n_poses} poses, model "
        f"{d.dm.model}, setup {d.dm.setup.name}; measure in the 'order' and fill the "
        "readout columns",
    )
    write_poses(folder / "design.csv", d, d.first_rad, d.second_rad, comments)
    for name, ev in d.baselines.items():
        if ev is not None:
            write_poses(folder / f"baseline_{name}.csv", d, ev.first_rad, ev.second_rad,
                        (f"baseline {name} of the design: {ev.n_poses} poses",))  # fmt: skip
    atomic_write_json(folder / "design.json", d.to_json())
    figures = {
        "poses": plot_design_poses(d, folder / "design_poses.png", candidates).name,
        "standard errors": plot_design_stderr(d, folder / "design_stderr.png").name,
    }
    markdown = render_design_markdown(d, figures)
    atomic_write_text(folder / "report.md", markdown)
    html = markdown_to_html(markdown, title="isp-jax design", base_dir=folder)
    atomic_write_text(folder / "report.html", html)
