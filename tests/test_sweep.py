"""Chunked, vmapped, sharded sweeps (isp_jax.sweep) and ``isp-jax sweep``."""

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import run_two_processes

from isp_jax.cli import main
from isp_jax.errors import InputError
from isp_jax.models import chain
from isp_jax.models.eta import eta
from isp_jax.sweep import QUANTITIES, device_mesh, pose_surface, sweep_grid, sweep_points

ARCSEC = np.pi / (180 * 3600)


def test_sweep_grid_equals_direct_evaluation_with_a_padded_last_chunk():
    a, b = np.linspace(-1, 1, 5), np.linspace(0, 2, 9)  # 45 points, chunk 7: last one padded
    out = sweep_grid(lambda x, y: jnp.sin(x) * y**2, [a, b], chunk_size=7)
    assert out.shape == (5, 9) and out.dtype == np.float64
    np.testing.assert_allclose(out, np.sin(a)[:, None] * b[None, :] ** 2, rtol=1e-15)


def test_row_blocks_and_flat_chunks_agree_on_three_axes():
    # rows of the first axis (one vmap per axis) when a row fits the chunk, flat indices
    # when it does not: the same values, the last block padded in both
    axes = [np.linspace(-1, 1, 7), np.linspace(0, 2, 5), np.linspace(-0.5, 0.5, 3)]

    def fn(x, y, z):
        return {"v": jnp.arctan2(jnp.sin(x) + z, 1.0 + y**2), "w": jnp.stack([x * y, z])}

    rows = sweep_grid(fn, axes, chunk_size=40)  # 15 points per row: blocks of 2 rows, padded
    flat = sweep_grid(fn, axes, chunk_size=11)  # a row is more than the chunk: flat chunks
    x, y, z = np.meshgrid(*axes, indexing="ij")
    expected = np.arctan2(np.sin(x) + z, 1.0 + y**2)
    for out in (rows, flat):
        assert out["v"].shape == (7, 5, 3) and out["w"].shape == (7, 5, 3, 2)
        np.testing.assert_allclose(out["v"], expected, rtol=1e-15, atol=1e-16)
        np.testing.assert_allclose(out["w"][..., 0], x * y, rtol=1e-15)
    np.testing.assert_array_equal(rows["w"][..., 1], flat["w"][..., 1])


def test_one_compiled_program_serves_every_chunk():
    traces = []

    def fn(x):
        traces.append(1)  # runs once per trace, not per call
        return x * 2.0

    out = sweep_points(fn, np.arange(100.0), chunk_size=16)  # 7 chunks
    np.testing.assert_array_equal(out, 2.0 * np.arange(100.0))
    assert len(traces) == 1


def test_sweep_points_maps_pytrees_in_and_out():
    pts = {"v": np.arange(12.0).reshape(4, 3), "s": np.arange(4.0)}
    out = sweep_points(lambda p: {"n": jnp.sum(p["v"]), "w": p["v"] * p["s"]}, pts, chunk_size=3)
    np.testing.assert_allclose(out["n"], pts["v"].sum(1))
    np.testing.assert_allclose(out["w"], pts["v"] * pts["s"][:, None])


def test_bad_inputs_raise_input_error():
    with pytest.raises(InputError, match="chunk_size"):
        sweep_points(lambda x: x, np.ones(3), chunk_size=0)
    with pytest.raises(InputError, match="leading axes"):
        sweep_points(lambda p: p[0], (np.ones(3), np.ones(4)))
    with pytest.raises(InputError, match="axes"):
        sweep_grid(lambda x: x, [np.ones((2, 2))])
    with pytest.raises(InputError, match="quantity"):
        pose_surface("nope", [0.0], [0.0])


def test_pose_surfaces_match_the_models():
    om, al = np.linspace(-40, 40, 9), np.linspace(-20, 20, 5)
    o, a = np.meshgrid(np.deg2rad(om), np.deg2rad(al))  # rows α, columns Ω
    surfaces = {name: pose_surface(name, om, al, chunk_size=8) for name in QUANTITIES}
    np.testing.assert_allclose(surfaces["eta"], np.rad2deg(eta(o, a)), atol=1e-13)
    az, el = chain.readout("paper", {}, chain.counter_rotated_commands(o, a))
    np.testing.assert_allclose(surfaces["readout_az"], np.rad2deg(az), atol=1e-13)
    np.testing.assert_allclose(surfaces["gap_az"], (az + eta(o, a)) / ARCSEC, atol=1e-8)
    np.testing.assert_allclose(surfaces["gap_el"], el / ARCSEC, atol=1e-8)
    # platform turn -Ω about an axis at α from vertical: twist 2 atan(tan θ cos α), θ = -Ω/2
    h = -o / 2
    exact = 2 * np.arctan(np.tan(h) * np.cos(a)) - 2 * np.arcsin(np.sin(h) * np.cos(a))
    np.testing.assert_allclose(surfaces["twist_gap"], exact / ARCSEC, atol=1e-7)


def test_elevation_outer_gap_el_is_zero_and_altaz_reads_its_commands():
    om, al = np.linspace(-40, 40, 5), np.linspace(-20, 20, 3)
    assert np.max(np.abs(pose_surface("gap_el", om, al, setup="elevation_outer"))) < 1e-9
    np.testing.assert_allclose(
        pose_surface("readout_el", om, al, setup="altaz"), np.repeat(al[:, None], 5, 1), atol=1e-12
    )


SHARDED = textwrap.dedent(
    """
    import numpy as np, jax, jax.numpy as jnp
    from isp_jax.sweep import device_mesh, pose_surface, sweep_grid
    assert len(jax.devices()) == 2, jax.devices()
    om, al = np.linspace(-40, 40, 13), np.linspace(-20, 20, 7)
    two = pose_surface("gap_az", om, al, chunk_size=9)  # rounded up to 10 = 2 x 5
    one = pose_surface("gap_az", om, al, chunk_size=9, mesh=device_mesh(jax.devices()[:1]))
    np.testing.assert_array_equal(two, one)
    sharded_fn = sweep_grid(lambda x: jnp.cos(x), [np.linspace(0, 1, 11)], chunk_size=4)
    np.testing.assert_allclose(sharded_fn, np.cos(np.linspace(0, 1, 11)), rtol=1e-15)
    print("OK", device_mesh().size)
    """
)


def test_sharded_over_two_cpu_devices_equals_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    env.pop("ISP_JAX_NO_GLOBAL_X64", None)
    proc = subprocess.run(
        [sys.executable, "-c", SHARDED], env=env, capture_output=True, text=True, timeout=240
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("OK 2")


def test_device_mesh_is_one_dimensional_over_all_devices():
    mesh = device_mesh()
    assert mesh.axis_names == ("d",) and mesh.devices.ndim == 1


def test_cli_sweep_writes_npz_and_png(tmp_path):
    out = tmp_path / "sweep"
    rc = main(["sweep", "--quantity", "gap_az", "--omega=-10:10:5", "--alpha=-5:5:3",
               "--chunk", "4", "--out", str(out)])  # fmt: skip
    assert rc == 0
    data = np.load(out / "sweep.npz")
    assert data["surface"].shape == (3, 5)
    assert str(data["unit"]) == "arcsec" and str(data["quantity"]) == "gap_az"
    np.testing.assert_allclose(data["omega_deg"], np.linspace(-10, 10, 5))
    assert list(data["axes"]) == ["alpha_deg", "omega_deg"]
    assert (out / "sweep.png").stat().st_size > 1000
    assert not list(out.glob(".staging-*"))


@pytest.mark.parametrize(
    "argv",
    [
        ["--omega", "1:2"],
        ["--alpha", "a:b:3"],
        ["--omega", "0:10:0"],
        ["--omega", "0:1000:3"],
        ["--setup", "nope"],
        ["--chunk", "0"],
    ],
)
def test_cli_sweep_bad_options_exit_2(argv, tmp_path, capsys):
    assert main(["sweep", *argv, "--out", str(tmp_path / "x")]) == 2
    assert "error" in capsys.readouterr().err
    assert not (tmp_path / "x" / "sweep.npz").exists()


def test_cli_sweep_help_names_units(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = capsys.readouterr().out
    for word in ("degrees", "arcsec", "--chunk", "--omega", "--alpha", "--quantity", "--setup"):
        assert word in text


@pytest.mark.slow
def test_4096_by_4096_surface_in_bounded_chunks():
    om, al = np.linspace(-40, 40, 4096), np.linspace(-20, 20, 4096)
    surface = pose_surface("eta", om, al, chunk_size=65_536)
    assert surface.shape == (4096, 4096)
    o, a = np.deg2rad(om[::1023])[None, :], np.deg2rad(al[::1023])[:, None]
    np.testing.assert_allclose(surface[::1023, ::1023], np.rad2deg(eta(o, a)), atol=1e-12)


def _experiment(name):
    path = Path(__file__).resolve().parents[1] / "experiments" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"experiment_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_experiments_write_their_figures_and_headline_numbers(tmp_path):
    # each experiment writes a whole result folder (replaced as one): one folder each
    small = ["--n-omega", "9", "--n-alpha", "5", "--out"]
    summary = _experiment("figure7").main([*small, str(tmp_path / "f7")])
    assert summary["max_eta_deg"] == pytest.approx(
        40.0 - np.rad2deg(2 * np.arcsin(np.sin(np.deg2rad(20)) * np.cos(np.deg2rad(20))))
    )
    assert (tmp_path / "f7" / "figure7.png").exists()
    results = _experiment("paper_gap").main([*small, str(tmp_path / "gap")])
    written = json.loads((tmp_path / "gap" / "paper_gap.json").read_text())
    for name in ("gap_az", "gap_el", "twist_gap"):
        grid_max = written[name]["max_abs_paper_grid_arcsec"]
        assert grid_max == results[name]["max_abs_paper_grid_arcsec"]
        assert (tmp_path / "gap" / f"paper_{name}.png").exists()
    # the 63-pose grid's extreme corner (Ω, α) = (±20°, -20°): E = asin(sin α cos α (cos Ω - 1))
    a, o = np.deg2rad(-20.0), np.deg2rad(20.0)
    corner_el = np.arcsin(np.sin(a) * np.cos(a) * (np.cos(o) - 1)) / ARCSEC
    assert written["gap_el"]["max_abs_paper_grid_arcsec"] == pytest.approx(abs(corner_el))


MULTI_PROCESS = textwrap.dedent(
    """
    import sys
    import jax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    pid, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    jax.distributed.initialize(f"localhost:{port}", num_processes=2, process_id=pid)
    import numpy as np
    from isp_jax.sweep import pose_surface
    assert jax.process_count() == 2 and len(jax.devices()) == 2 and len(jax.local_devices()) == 1
    s = pose_surface("gap_az", np.linspace(-40, 40, 13), np.linspace(-20, 20, 7), chunk_size=10)
    np.save(out, s)
    """
)


@pytest.mark.slow
def test_same_code_under_jax_distributed_two_processes(tmp_path):
    """Two processes (one CPU device each) under jax.distributed give the one-process surface."""
    outs = [tmp_path / f"out{i}.npy" for i in range(2)]
    run_two_processes(MULTI_PROCESS, outs)
    ref = pose_surface("gap_az", np.linspace(-40, 40, 13), np.linspace(-20, 20, 7), chunk_size=10)
    for out in outs:
        np.testing.assert_array_equal(np.load(out), ref)


def test_cli_sweep_grid_spec_is_the_grid_syntax_of_every_command(tmp_path):
    """``--grid A:B:STEP,C:D:STEP`` (steps, negative values written plainly, as predict's
    and simulate's) gives the same axes as the count form it replaces."""
    out = tmp_path / "s"
    rc = main(["sweep", "--quantity", "eta", "--grid", "-10:10:5,-5:5:5", "--out", str(out)])
    assert rc == 0
    data = np.load(out / "sweep.npz")
    np.testing.assert_allclose(data["omega_deg"], np.arange(-10.0, 10.1, 5.0))
    np.testing.assert_allclose(data["alpha_deg"], [-5.0, 0.0, 5.0])
    assert data["surface"].shape == (3, 5)


def test_cli_sweep_grid_and_counts_together_are_refused(tmp_path, capsys):
    both = ["--grid", "-10:10:5,-5:5:5", "--omega", "-10:10:5"]
    argv = ["sweep", *both, "--out", str(tmp_path / "x")]
    assert main(argv) == 2
    assert "--grid gives both axes" in capsys.readouterr().err
