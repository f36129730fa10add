"""Adversarial: no file a user keeps at, beside or inside a result is changed by a command
that did not write it (issue 32's writes family).

Families: an existing file at ``--out FILE`` that isp-jax did not write (or that was edited
since: the stamp's hash); a file named like a derived sibling (the sampler's checkpoint, a
stale stage ``.NAME.isp-jax-new-<pid>-<hex>`` or ``-old-``); files and folders a user adds
into a previous result (found by the manifest's names and hashes) before the run or
while it runs (at the swap); reruns of every command into its own previous output; a long
legal ``--out``; a summary that cannot be printed after the result was written.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import refused_in_one_line as _refused
from helpers import run_cli as _run
from helpers import snapshot as _snapshot

from isp_jax.errors import InputError
from isp_jax.outputs import (
    MANIFEST,
    STAGE_MARK,
    atomic_write_text,
    current_command,
    current_output_file,
    is_result_dir,
    read_manifest,
    recover,
    staged_output_dir,
    written_by_isp_jax,
)

DATA = Path(__file__).parent / "data"
NIGHTS = [DATA / "auxtel_20200125.dat", DATA / "auxtel_20200219.dat"]
GRID_SPEC = "--grid=-10:10:10,-10:0:10"
ROOT = str(Path(__file__).resolve().parents[1])  # the checkout, first on the path


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _result(folder: Path, files: dict[str, str], command: str = "fit") -> None:
    with staged_output_dir(folder, command=command) as stage:
        for name, text in files.items():
            atomic_write_text(stage / name, text)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """A simulated grid, a model fitted to it (model.json), targets and a .mod file."""
    from isp_jax import build_problem, fit, simulate_grid
    from isp_jax.apply.model import CalibrationModel
    from isp_jax.data import parse_grid_spec, write_grid

    root = tmp_path_factory.mktemp("inputs")
    grid = simulate_grid(poses=parse_grid_spec("-20:20:10,-20:10:10"), noise_arcsec=1.0)
    write_grid(root / "g.csv", grid)
    result = fit(build_problem(grid, free=("ac_zero_az", "ac_zero_el")))
    CalibrationModel.from_fit(result).save(root / "model.json")
    (root / "t.csv").write_text("turntable_az_deg,turntable_el_deg,target_az_deg,target_el_deg\n"
                                "5,-5,0.001,0.001\n")  # fmt: skip
    mod = root / "a.mod"
    mod.write_text("test\nT 80 0.93 0.98\n IA 12.0 0.9\n IE -3.0 0.5\nEND\n")
    return {"grid": root / "g.csv", "model": root / "model.json", "targets": root / "t.csv",
            "mod": mod}  # fmt: skip


def _file_command(name: str, inputs) -> list:
    return {
        "simulate": ["simulate", GRID_SPEC],
        "predict": ["predict", inputs["model"], "--grid=-10:10:10,-10:0:10"],
        "correct": ["correct", inputs["model"], "--targets", inputs["targets"]],
        "compare": ["compare", inputs["mod"], inputs["mod"]],
    }[name]


FILE_COMMANDS = ("simulate", "predict", "correct", "compare")
#: the reruns: correct compiles its Newton solve (a few seconds): slow tier
RERUNS = [pytest.param(c, marks=pytest.mark.slow) if c == "correct" else c for c in FILE_COMMANDS]
USERS_FILES = {
    "notes": "my notes\n",
    "a grid of the user's": "turntable_az_deg,turntable_el_deg\n0,0\n",
    "a JSON of the user's": '{"mine": true}\n',
    "a fake stamp": "# isp-jax-output: simulate 0.1.0 sha256 0000\nmine\n",
}


# ---------------------------------------------------------------- --out FILE


@pytest.mark.parametrize("text", USERS_FILES.values(), ids=USERS_FILES.keys())
@pytest.mark.parametrize("command", FILE_COMMANDS)
def test_a_users_file_at_out_is_never_replaced(tmp_path, capsys, inputs, command, text):
    out = tmp_path / "user.txt"
    out.write_text(text)
    code, err, _ = _run([*_file_command(command, inputs), "--out", out], capsys)
    _refused(code, err, "--out", "did not write")
    assert out.read_text() == text


@pytest.mark.parametrize("command", RERUNS)
def test_a_command_reruns_into_its_own_file_but_not_once_it_is_edited(tmp_path, capsys, inputs,
                                                                    command):  # fmt: skip
    out = tmp_path / ("o.json" if command == "compare" else "o.csv")
    words = _file_command(command, inputs)
    for _ in range(2):  # the rerun replaces its own output
        code, err, _ = _run([*words, "--out", out], capsys)
        assert code in (0, 3), err
        assert written_by_isp_jax(out)
    if command == "compare":  # a note added to the JSON (a blank alone changes no content)
        edited = json.dumps(json.loads(out.read_text()) | {"my_note": "checked"}, indent=2)
    else:
        edited = out.read_text() + "# my note\n"
    out.write_text(edited)
    code, err, _ = _run([*words, "--out", out], capsys)
    _refused(code, err, "changed since")
    assert out.read_text() == edited


def test_an_empty_file_at_out_holds_nothing_to_lose(tmp_path, capsys):
    out = tmp_path / "made-by-mktemp.csv"
    out.write_text("")
    code, err, _ = _run(["simulate", GRID_SPEC, "--out", out], capsys)
    assert code == 0, err
    assert written_by_isp_jax(out)


STAMPED = {"text": ("o.csv", "a,b\n1,2\n"), "json": ("o.json", {"a": [1.5, None], "b": "x"})}


@pytest.mark.parametrize("name, body", STAMPED.values(), ids=STAMPED.keys())
def test_the_stamp_holds_the_hash_of_the_rest(tmp_path, name, body):
    from isp_jax.outputs import atomic_write_json

    path = tmp_path / name
    token, command = current_output_file.set(str(path)), current_command.set("predict")
    try:
        (atomic_write_json if name.endswith(".json") else atomic_write_text)(path, body)
    finally:
        current_output_file.reset(token)
        current_command.reset(command)
    data = path.read_bytes()
    if name.endswith(".csv"):
        first, rest = data.split(b"\n", 1)
        assert first.split()[-1].decode() == hashlib.sha256(rest).hexdigest()
        assert rest.decode() == body
    else:
        obj = json.loads(data)
        stamp = obj.pop("isp_jax_output")
        canonical = json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
        assert stamp["sha256"] == hashlib.sha256(canonical).hexdigest() and obj == body
    assert written_by_isp_jax(path)
    path.write_bytes(data.replace(b"1", b"7"))
    assert not written_by_isp_jax(path)


# ---------------------------------------------------------------- derived siblings


def test_a_users_file_named_like_the_checkpoint_is_not_replaced(tmp_path, capsys, inputs):
    beside = tmp_path / "samp.chain-checkpoint.npz"
    beside.write_text("the user's own file")
    code, err, _ = _run(["sample", inputs["grid"], "--free", "ac_zero_az", "--steps", "20",
                         "--out", tmp_path / "samp"], capsys)  # fmt: skip
    _refused(code, err, "checkpoint", "not a chain checkpoint")
    assert beside.read_text() == "the user's own file" and not (tmp_path / "samp").exists()


@pytest.mark.parametrize("kind", ["new", "old"])
@pytest.mark.parametrize("content", ["files", "empty"])
def test_a_users_folder_named_like_a_stale_stage_is_kept(tmp_path, kind, content):
    out = tmp_path / "res"
    _result(out, {"fit.json": "{}"})
    mine = tmp_path / f".res.isp-jax-{kind}-999999999-abcdef12"  # no such process
    mine.mkdir()
    if content == "files":
        (mine / "thesis.tex").write_text("precious")
    recover(out)
    _result(out, {"fit.json": "new"})
    assert mine.is_dir() and (content == "empty" or (mine / "thesis.tex").read_text() == "precious")


def test_a_killed_stage_is_still_cleaned(tmp_path):
    out = tmp_path / "res"
    stage = tmp_path / ".res.isp-jax-new-999999999-abcdef12"
    stage.mkdir()
    (stage / STAGE_MARK).write_bytes(os.fsencode(stage.name) + b"\n")
    (stage / "fit.json").write_text("partial")
    recover(out)
    assert not stage.exists()


# ---------------------------------------------------------------- inside a previous result

INSIDE = {
    "an empty folder": lambda out: (out / "mine").mkdir(),
    "an empty nested folder": lambda out: (out / "sub" / "mine").mkdir(),
    "an edited report": lambda out: (out / "report.md").write_text("# results\nmy notes\n"),
    "an edited file in a sub-folder": lambda out: (out / "sub" / "a.txt").write_text("mine"),
    "a file": lambda out: (out / "notes.txt").write_text("mine"),
    "a link to a folder": lambda out: (out / "link").symlink_to(out.parent),
}


@pytest.mark.parametrize("edit", INSIDE.values(), ids=INSIDE.keys())
def test_a_previous_result_holding_the_users_work_is_not_replaced(tmp_path, capsys, edit):
    out = tmp_path / "prev"
    _result(out, {"report.md": "# results\n", "sub/a.txt": "a"})
    edit(out)
    assert not is_result_dir(out)
    before = _snapshot(out)
    with pytest.raises(InputError, match="did not write"), staged_output_dir(out):
        pytest.fail("the body must not run")
    code, err, _ = _run(["fit", "--out", out], capsys)
    _refused(code, err, "did not write")
    assert _snapshot(out) == before and (out / "sub").is_dir()


@pytest.mark.parametrize("edit", INSIDE.values(), ids=INSIDE.keys())
def test_the_users_work_appearing_during_a_run_stops_the_swap(tmp_path, edit):
    out = tmp_path / "prev"
    _result(out, {"report.md": "# results\n", "sub/a.txt": "a"})
    with pytest.raises(InputError, match="while the command ran"):
        with staged_output_dir(out) as stage:
            atomic_write_text(stage / "report.md", "# new\n")
            edit(out)  # the user, while the command runs
    assert (out / "sub").is_dir() and read_manifest(out)["files"] == ["report.md", "sub/a.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["prev"]  # no stage left
    edit_shown = _snapshot(out)
    assert edit_shown  # the user's work and the previous result, both in place


def test_a_folder_made_at_out_during_the_run_is_not_replaced(tmp_path):
    out = tmp_path / "new"
    with pytest.raises(InputError, match="while the command ran"), staged_output_dir(out) as stage:
        atomic_write_text(stage / "fit.json", "{}")
        out.mkdir()
        (out / "mine.txt").write_text("mine")
    assert (out / "mine.txt").read_text() == "mine"


def test_the_previous_result_is_deleted_file_by_file(tmp_path, monkeypatch):
    """A file slipped in after the last check (between the renames) is kept, visible."""
    import isp_jax.outputs as outputs

    out = tmp_path / "prev"
    _result(out, {"fit.json": "old"})
    discard = outputs._discard

    def late(old):
        (old / "late.txt").write_text("mine")
        return discard(old)

    monkeypatch.setattr(outputs, "_discard", late)
    with pytest.warns(UserWarning, match="kept in"):
        _result(out, {"fit.json": "new"})
    kept = [p for p in tmp_path.iterdir() if "kept" in p.name]
    assert (out / "fit.json").read_text() == "new"
    assert len(kept) == 1 and (kept[0] / "late.txt").read_text() == "mine"
    assert not (kept[0] / "fit.json").exists()


def test_a_manifest_without_hashes_still_reads(tmp_path):
    out = tmp_path / "prev"
    out.mkdir()
    (out / "fit.json").write_text("{}")
    (out / MANIFEST).write_text(json.dumps({"command": "fit", "version": "0.0.9",
                                            "files": ["fit.json"]}))  # fmt: skip
    assert is_result_dir(out)
    _result(out, {"fit.json": "new"})
    assert (out / "fit.json").read_text() == "new"


# ---------------------------------------------------------------- reruns of every command


def _folder_command(name: str, inputs) -> list:
    return {
        "fit": ["fit", inputs["grid"], "--free", "ac_zero_az,ac_zero_el"],
        "sweep": ["sweep", "--omega=-10:10:5", "--alpha=-5:5:3"],
        "design": [
            "design",
            "--n-poses",
            "6",
            "--free",
            "ac_zero_az,ac_zero_el",
            "--restarts",
            "1",
        ],
        "apply": ["apply", inputs["model"], inputs["grid"]],
        "export": ["export", inputs["model"], "--grid=-10:10:10,-10:0:10"],
        "sample": [
            "sample",
            inputs["grid"],
            "--free",
            "ac_zero_az",
            "--steps",
            "60",
            "--walkers",
            "8",
        ],
        "fit nights": ["fit", *NIGHTS, "--terms", "IA,IE"],
    }[name]


FOLDER_COMMANDS = {  # each writes its figures and report: seconds, slow tier
    "fit": pytest.mark.slow,
    "apply": pytest.mark.slow,
    "export": pytest.mark.slow,
    "sweep": pytest.mark.slow,
    "design": pytest.mark.slow,
    "sample": pytest.mark.slow,
    "fit nights": pytest.mark.slow,
}


@pytest.mark.parametrize("command", [pytest.param(c, marks=m) for c, m in FOLDER_COMMANDS.items()])
def test_a_command_reruns_into_its_own_result_folder(tmp_path, capsys, inputs, command):
    out = tmp_path / "o"
    words = _folder_command(command, inputs)
    for run in range(2):
        code, err, _ = _run([*words, "--out", out, "--quiet"], capsys)
        assert code in (0, 3), err
        assert is_result_dir(out), run
    (out / "mine.txt").write_text("mine")
    code, err, _ = _run([*words, "--out", out, "--quiet"], capsys)
    _refused(code, err, "did not write")
    assert (out / "mine.txt").read_text() == "mine"


@pytest.mark.slow
def test_validate_reruns_into_its_own_file(tmp_path, capsys):
    out = tmp_path / "v.json"
    words = ["validate", *NIGHTS, DATA / "auxtel_20200314.dat", "--terms", "IA,IE",
             "--no-hierarchical", "--refresh", "3", "--out", out]  # fmt: skip
    for _ in range(2):
        code, err, _ = _run(words, capsys)
        assert code in (0, 3), err
        assert written_by_isp_jax(out)


# ---------------------------------------------------------------- names and the terminal


def test_a_long_legal_out_is_written(tmp_path, capsys):
    name = "r" * 250  # legal (NAME_MAX 255); its tagged siblings are not
    code, err, _ = _run(["simulate", GRID_SPEC, "--out", tmp_path / f"{name}.csv"], capsys)
    assert code == 0, err
    _result(tmp_path / name, {"fit.json": "{}"})
    _result(tmp_path / name, {"fit.json": "again"})
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([name, f"{name}.csv"])


def test_a_summary_that_cannot_be_printed_says_so_after_the_result(tmp_path, capsys, monkeypatch):
    import isp_jax.cli.options as options

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")  # what print gives on > /dev/full

    monkeypatch.setattr(options, "print_summary", full)
    out = tmp_path / "g.csv"
    code, err, _ = _run(["simulate", GRID_SPEC, "--out", out], capsys)
    _refused(code, err, "results are written to", "No space left")
    assert written_by_isp_jax(out)


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full here")
def test_a_summary_that_cannot_be_printed_says_the_result_is_written(tmp_path):
    out = tmp_path / "g.csv"
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "isp_jax", "simulate", GRID_SPEC, "--out",
                               str(out)], stdout=full, stderr=subprocess.PIPE, text=True,
                              check=False, env=os.environ | {"PYTHONPATH": ROOT})  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "results are written to" in proc.stderr and "Traceback" not in proc.stderr
    assert written_by_isp_jax(out)
