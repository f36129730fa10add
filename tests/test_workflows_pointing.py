"""Each pointing-side command both ways: ``isp-jax CMD ...`` (in-process) and
``isp_jax.workflows.CMD.run(...).write(D)`` give the same folder: the same files, the
same numbers in every JSON and CSV, the same text of every report and model file (PNG
bytes and the manifest's times and hashes aside), and ``to_json()`` is the main JSON
written, whether or not anything was written."""

import ast
import csv
import json
import math
import re
from pathlib import Path

import pytest

from isp_jax import workflows
from isp_jax.cli import main

DATA = Path(__file__).parent / "data"
AUXTEL = DATA / "auxtel_20220406.dat"
NIGHTS = [DATA / "auxtel_20200219.dat", DATA / "auxtel_20200314.dat"]
MODELS = (DATA / "auxtel_20200219_fauto.mod", DATA / "auxtel_20220406_fauto.mod")
MANIFEST = "isp-jax.json"
#: entries that are not results: times (model.json's provenance, a chain's wall time), the
#: stamp of a single output file (its hash of the rest, compared entry by entry here); each
#: must be there on both sides
TIMES = ("written", "wall_s", "isp_jax_output")


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _same(a, b, where: str) -> None:
    """``a`` and ``b`` (parsed JSON) hold the same keys, texts and numbers (rel 1e-9)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for key in a:
            if key not in TIMES:
                _same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{k}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), (where, a, b)
    else:
        assert a == b, (where, a, b)


def _csv_rows(path: Path) -> list[list]:
    def cell(text):
        try:
            return float(text)
        except ValueError:
            return text

    with path.open(newline="", encoding="utf-8") as f:
        return [[cell(c) for c in row] for row in csv.reader(f)]


def _same_folder(cli: Path, lib: Path) -> None:
    files = sorted(p.name for p in cli.iterdir())
    assert files == sorted(p.name for p in lib.iterdir())
    for name in files:
        a, b = cli / name, lib / name
        if name == MANIFEST:  # its times and hashes differ: the files it lists must not
            listed = [json.loads(p.read_text())["files"] for p in (a, b)]
            assert sorted(map(str, listed[0])) == sorted(map(str, listed[1]))
        elif name.endswith(".json"):
            _same(json.loads(a.read_text()), json.loads(b.read_text()), name)
        elif name.endswith(".csv"):
            _same(_csv_rows(a), _csv_rows(b), name)
        elif name.endswith((".md", ".mod", ".katpoint")):  # a posterior's time said aside
            texts = [re.sub(r"time: [0-9.]+ s", "time: _ s", p.read_text()) for p in (a, b)]
            assert texts[0] == texts[1], name
        # PNG, HTML (embeds the PNGs) and npz bytes are not compared


def _cli(argv: list[str], out: Path) -> int:
    return main([*argv, "--quiet", "--out", str(out)])


@pytest.mark.slow
def test_fit_of_a_run_both_ways(tmp_path):
    cli, lib = tmp_path / "cli", tmp_path / "lib"
    assert _cli(["fit", str(AUXTEL), "--reject", "3"], cli) == 0
    result = workflows.fit.run(AUXTEL, reject=3.0)
    in_memory = result.to_json()
    result.write(lib)
    _same_folder(cli, lib)
    _same(json.loads((lib / "fit.json").read_text()), in_memory, "to_json")
    assert {"loo_rms_arcsec", "outlier_candidates", "envelope", "worst_stars"} <= set(in_memory)
    assert result.failure() is None and result.trusted


@pytest.mark.slow
def test_calibrate_is_run_then_write(tmp_path):
    done = workflows.fit.calibrate(AUXTEL, terms="IA,IE,CA,AN,AW", out=tmp_path / "d")
    assert done.out == tmp_path / "d" and done.report.is_file()
    assert [p.name for p in done.files()] == sorted(p.name for p in done.files())
    _same(json.loads((done.out / "fit.json").read_text()), done.to_json(), "fit.json")
    alone = workflows.fit.run(AUXTEL, terms="IA,IE,CA,AN,AW").to_json()
    _same(alone, done.to_json(), "run")


def test_fit_of_several_nights_both_ways(tmp_path):
    cli, lib = tmp_path / "cli", tmp_path / "lib"
    code = _cli(["fit", *map(str, NIGHTS), "--terms", "IA,IE,CA,AN,AW"], cli)
    result = workflows.fit_nights.run(NIGHTS, terms="IA,IE,CA,AN,AW")
    assert code == (0 if result.failure() is None else 3)
    result.write(lib)
    _same_folder(cli, lib)
    assert {f"model_{k + 1}_{p.stem}.mod" for k, p in enumerate(NIGHTS)} <= {
        p.name for p in lib.iterdir()}  # fmt: skip


def test_compare_both_ways(tmp_path):
    cli, lib = tmp_path / "cli.json", tmp_path / "lib.json"
    code = _cli(["compare", *map(str, MODELS)], cli)
    result = workflows.compare.run(*map(str, MODELS))
    assert code == (0 if result.failure() is None else 3)
    result.write(lib)
    _same(json.loads(cli.read_text()), json.loads(lib.read_text()), "compare")
    written = json.loads(lib.read_text())
    assert written.pop("isp_jax_output")  # the stamp of a single output file
    _same(written, result.to_json(), "to_json")


def test_validate_both_ways(tmp_path):
    cli, lib = tmp_path / "cli.json", tmp_path / "lib.json"
    argv = ["validate", *map(str, [*NIGHTS, AUXTEL]), "--no-hierarchical", "--refresh", "4",
            "--terms", "IA,IE,CA,AN,AW"]  # fmt: skip
    assert _cli(argv, cli) == 0
    result = workflows.validate.run([*NIGHTS, AUXTEL], refresh=4, hierarchical=False,
                                    terms="IA,IE,CA,AN,AW")  # fmt: skip
    result.write(lib)
    _same(json.loads(cli.read_text()), json.loads(lib.read_text()), "validate")
    assert result.failure() is None


@pytest.mark.slow
def test_sample_both_ways(tmp_path):
    cli, lib = tmp_path / "cli", tmp_path / "lib"
    argv = ["sample", str(AUXTEL), "--terms", "IA,IE,CA,AN,AW", "--steps", "300", "--seed", "3",
            "--no-progress"]  # fmt: skip
    code = _cli(argv, cli)
    result = workflows.sample.run(AUXTEL, terms="IA,IE,CA,AN,AW", steps=300, seed=3,
                                  checkpoint_for=lib)  # fmt: skip
    assert code == (0 if result.failure() is None else 3)
    result.write(lib)
    _same_folder(cli, lib)
    assert (lib / "chain.npz").is_file() and not workflows.sample.checkpoint_path(lib).exists()


@pytest.mark.slow
def test_sample_of_several_nights_both_ways(tmp_path):
    cli, lib = tmp_path / "cli", tmp_path / "lib"
    argv = ["sample", *map(str, NIGHTS), "--terms", "IA,IE,CA", "--steps", "400",
            "--max-steps", "400", "--no-progress"]  # fmt: skip
    code = _cli(argv, cli)
    result = workflows.sample_nights.run(NIGHTS, terms="IA,IE,CA", steps=400, max_steps=400)
    assert code == (0 if result.failure() is None else 3)
    result.write(lib)
    _same_folder(cli, lib)


#: what opens, stages or writes a file, or prints a summary
WRITERS = {"open", "staged_output_dir", "atomic_write_text", "atomic_write_json", "atomic_file",
           "write_model", "write_mod", "write_residuals", "savez", "copyfile", "write_text",
           "write_bytes", "mkdir", "unlink", "print_summary"}  # fmt: skip


@pytest.mark.parametrize("command", ["fit", "sample", "validate", "compare"])
def test_the_cli_module_writes_nothing_itself(command):
    """The command's CLI module parses, calls one workflow and hands its result to
    ``finish``: it opens, stages and writes no file and prints no summary of its own."""
    path = Path(workflows.__file__).parent.parent / "cli" / f"{command}.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    called = {getattr(n.func, "id", getattr(n.func, "attr", None))
              for n in ast.walk(tree) if isinstance(n, ast.Call)}  # fmt: skip
    assert not called & WRITERS
    assert "finish" in called
