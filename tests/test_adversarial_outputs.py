"""Adversarial: no path a user can type destroys a file that the command did not write.

Issue 21's families: ``--out`` naming a device, the empty string, the current folder or
one above it, a folder holding the command's inputs; a manifest that is not one (``{}``)
or a folder holding files its manifest does not list; symbolic links (followed, never
replaced); errors naming hidden temporary files. Every case runs through
:func:`isp_jax.cli.main` (exit 2, one line, nothing touched) or the one atomic write
(:func:`isp_jax.outputs.atomic_file`).
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest
from helpers import refused_in_one_line as _refused
from helpers import run_cli as _run
from helpers import snapshot as _snapshot

from isp_jax.errors import InputError
from isp_jax.outputs import (
    MANIFEST,
    atomic_file,
    atomic_write_text,
    check_output_dir,
    current_inputs,
    is_result_dir,
    staged_output_dir,
)

FILE_COMMANDS = {
    "simulate": ["simulate"],
    "predict": ["predict", "MODEL", "--grid", "paper"],
    "correct": ["correct", "MODEL", "--targets", "TARGETS"],
}
DIR_COMMANDS = {
    "fit": ["fit"],
    "sample": ["sample"],
    "sweep": ["sweep"],
    "design": ["design", "--n-poses", "10"],
    "apply": ["apply", "MODEL", "GRID"],
}


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def _argv(tmp_path, words):
    """The command's words with its input placeholders as (missing) files in tmp_path."""
    names = {"MODEL": "model.json", "TARGETS": "targets.csv", "GRID": "g.csv"}
    return [str(tmp_path / names[w]) if w in names else w for w in words]


# ---------------------------------------------------------------- devices and names

_HAS_DEV = pytest.mark.skipif(not os.path.exists("/dev/null"), reason="no /dev here")
_HAS_FIFO = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
# /dev/stdout is a link to whatever the test runner made of file descriptor 1 (under
# pytest's capture a regular file, which is then followed): a pipe stands in for it
DEVICES = [
    pytest.param("/dev/null", id="dev-null", marks=_HAS_DEV),
    pytest.param("FIFO", id="named-pipe", marks=_HAS_FIFO),
    pytest.param("LINK-TO-FIFO", id="link-to-a-pipe", marks=_HAS_FIFO),
]


def _device(tmp_path, device: str) -> str:
    if device in ("FIFO", "LINK-TO-FIFO"):
        fifo = tmp_path / "pipe"
        os.mkfifo(fifo)
        if device == "FIFO":
            return str(fifo)
        (tmp_path / "stdout").symlink_to(fifo)
        return str(tmp_path / "stdout")
    return device


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("command", FILE_COMMANDS)
def test_a_device_is_never_replaced_by_a_file(tmp_path, capsys, command, device):
    device = _device(tmp_path, device)
    before = os.stat(device).st_mode
    code, err, _ = _run([*_argv(tmp_path, FILE_COMMANDS[command]), "--out", device], capsys)
    _refused(code, err, "--out")
    assert "not a regular file" in err or "folder" in err
    assert os.stat(device).st_mode == before and not stat.S_ISREG(os.stat(device).st_mode)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("command", DIR_COMMANDS)
def test_a_device_is_not_a_result_folder(tmp_path, capsys, command, device):
    device = _device(tmp_path, device)
    code, err, _ = _run([*_argv(tmp_path, DIR_COMMANDS[command]), "--out", device], capsys)
    _refused(code, err, "--out")
    assert not stat.S_ISREG(os.stat(device).st_mode)


@pytest.mark.parametrize("blank", ["", "   "], ids=["empty", "spaces"])
@pytest.mark.parametrize("command", [*FILE_COMMANDS, *DIR_COMMANDS])
def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch, command, blank):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("precious")
    words = {**FILE_COMMANDS, **DIR_COMMANDS}[command]
    code, err, _ = _run([*_argv(tmp_path, words), "--out", blank], capsys)
    _refused(code, err, "--out")
    assert (tmp_path / "keep.txt").read_text() == "precious"


@pytest.mark.parametrize("where", [".", "..", "./", "sub/.."], ids=["dot", "parent", "dot-slash",
                                                                   "sub-parent"])  # fmt: skip
@pytest.mark.parametrize("command", DIR_COMMANDS)
def test_the_current_folder_or_one_above_is_refused(tmp_path, capsys, monkeypatch, command, where):
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    (work / MANIFEST).write_text(json.dumps({"command": "fit", "version": "0", "files": []}))
    monkeypatch.chdir(work)
    code, err, _ = _run([*_argv(tmp_path, DIR_COMMANDS[command]), "--out", where], capsys)
    _refused(code, err, "current folder")
    assert (work / "sub").is_dir() and (work / MANIFEST).is_file()


@pytest.mark.parametrize("command", FILE_COMMANDS)
def test_a_folder_is_not_an_output_file(tmp_path, capsys, command):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x.txt").write_text("x")
    code, err, _ = _run([*_argv(tmp_path, FILE_COMMANDS[command]), "--out", tmp_path / "d"],
                        capsys)  # fmt: skip
    _refused(code, err, "folder")
    assert (tmp_path / "d" / "x.txt").read_text() == "x"


# ---------------------------------------------------------------- the command's own inputs


def _result(folder: Path, files: dict[str, str], command: str = "fit") -> None:
    with staged_output_dir(folder, command=command) as stage:
        for name, text in files.items():
            atomic_write_text(stage / name, text)


INPUT_CASES = {
    "apply model in out": (["apply", "o/model.json", "o/g.csv"], "o"),
    "fit grid in out": (["fit", "o/g.csv"], "o"),
    "fit grid in a sub-folder of out": (["fit", "o/sub/g.csv"], "o"),
    "design given in out": (["design", "--n-poses", "9", "--given", "o/g.csv"], "o"),
    "sample grid in out": (["sample", "o/g.csv"], "o"),
    "predict out is its model": (["predict", "o/model.json", "--grid", "paper"], "o/model.json"),
    "correct out is its targets": (["correct", "o/model.json", "--targets", "o/g.csv"], "o/g.csv"),
    "simulate out is its truth": (["simulate", "--truth", "o/model.json"], "o/model.json"),
}


@pytest.mark.parametrize("words, out", INPUT_CASES.values(), ids=INPUT_CASES.keys())
def test_out_never_replaces_the_commands_input(tmp_path, capsys, monkeypatch, words, out):
    monkeypatch.chdir(tmp_path)
    _result(tmp_path / "o", {"model.json": "{}", "g.csv": "grid", "sub/g.csv": "grid"})
    before = _snapshot(tmp_path / "o")
    code, err, _ = _run([*words, "--out", out], capsys)
    _refused(code, err, "input")
    assert _snapshot(tmp_path / "o") == before


def test_library_output_folders_respect_current_inputs(tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "g.csv").write_text("grid")
    token = current_inputs.set((str(tmp_path / "o" / "g.csv"),))
    try:
        with pytest.raises(InputError, match="input"), staged_output_dir(tmp_path / "o"):
            pytest.fail("the body must not run")
    finally:
        current_inputs.reset(token)
    assert (tmp_path / "o" / "g.csv").read_text() == "grid"


# ---------------------------------------------------------------- the manifest

MANIFESTS = {
    "empty object": "{}",
    "array": "[]",
    "not json": "{not json",
    "binary": "\x00\x01",
    "no files": json.dumps({"command": "fit", "version": "0.1.0"}),
    "files not a list": json.dumps({"command": "fit", "version": "0.1.0", "files": "a.txt"}),
    "files of numbers": json.dumps({"command": "fit", "version": "0.1.0", "files": [1, 2]}),
    "command not a string": json.dumps({"command": 3, "version": "0.1.0", "files": []}),
    "no version": json.dumps({"command": "fit", "files": []}),
    "deep nesting": "[" * 50_000 + "]" * 50_000,
}


@pytest.mark.parametrize("text", MANIFESTS.values(), ids=MANIFESTS.keys())
def test_a_folder_with_a_bogus_manifest_is_not_wiped(tmp_path, text):
    folder = tmp_path / "thesis"
    folder.mkdir()
    (folder / MANIFEST).write_text(text)
    (folder / "chapter1.tex").write_text("precious")
    before = _snapshot(folder)
    assert not is_result_dir(folder)
    with pytest.raises(InputError, match="not an isp-jax result"):
        check_output_dir(folder)
    with pytest.raises(InputError), staged_output_dir(folder):
        pytest.fail("the body must not run")
    assert _snapshot(folder) == before


FOREIGN = {
    "a file beside the result": "notes.txt",
    "a file in a sub-folder": "sub/notes.txt",
    "a hidden file": ".notes",
}


@pytest.mark.parametrize("name", FOREIGN.values(), ids=FOREIGN.keys())
def test_a_result_folder_holding_a_users_file_is_not_wiped(tmp_path, capsys, name):
    out = tmp_path / "o"
    _result(out, {"fit.json": "{}", "sub/a.txt": "a"})
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).write_text("precious")
    before = _snapshot(out)
    code, err, _ = _run(["fit", "--out", out], capsys)
    _refused(code, err, "did not write", Path(name).name)
    assert _snapshot(out) == before


def test_a_valid_result_is_still_replaced_whole(tmp_path):
    out = tmp_path / "o"
    _result(out, {"fit.json": "old", "sub/a.txt": "a"})
    _result(out, {"fit.json": "new"})
    assert _snapshot(out).keys() == {"fit.json", MANIFEST}


# ---------------------------------------------------------------- symbolic links


def test_a_symlinked_out_folder_is_followed_not_replaced(tmp_path):
    target = tmp_path / "real"
    _result(target, {"fit.json": "old"})
    link = tmp_path / "link"
    link.symlink_to(target)
    _result(link, {"fit.json": "new"})
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert (target / "fit.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]  # nothing hidden left


def test_a_dangling_symlinked_out_folder_is_followed(tmp_path):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "made")
    _result(link, {"fit.json": "new"})
    assert link.is_symlink() and (tmp_path / "made" / "fit.json").read_text() == "new"


@pytest.mark.parametrize("mode", ["w", "wb"])
def test_an_atomic_write_through_a_symlink_replaces_its_target(tmp_path, mode):
    target = tmp_path / "data" / "grid.csv"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "grid.csv"
    link.symlink_to(target)
    with atomic_file(link, mode) as f:
        f.write("new" if mode == "w" else b"new")
    assert link.is_symlink() and target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "grid.csv"]
    assert sorted(p.name for p in target.parent.iterdir()) == ["grid.csv"]


def test_simulate_through_a_symlink_keeps_the_link(tmp_path, capsys):
    target = tmp_path / "real.csv"
    code, err, _ = _run(["simulate", "--grid=-10:10:10,-10:0:10", "--out", target], capsys)
    assert code == 0, err
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    code, err, _ = _run(["simulate", "--grid=-10:10:5,-10:0:10", "--seed", "3", "--out", link],
                        capsys)  # fmt: skip
    assert code == 0, err
    assert link.is_symlink() and "grid=-10:10:5" in target.read_text()


# ---------------------------------------------------------------- hidden temporaries


def test_a_failed_rename_names_the_file_not_the_temporary(tmp_path, monkeypatch):
    def refuse(src, dst):
        raise OSError(28, "No space left on device", src)

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OSError) as info:
        atomic_write_text(tmp_path / "fit.json", "{}")
    assert info.value.filename == str(tmp_path / "fit.json")
    assert list(tmp_path.iterdir()) == []  # the temporary file is gone


def test_a_failure_in_a_stage_names_the_result_folder(tmp_path):
    out = tmp_path / "res"
    with pytest.raises(OSError) as info, staged_output_dir(out) as stage:
        raise OSError(28, "No space left on device", str(stage / "fit.json"))
    assert info.value.filename == str(out / "fit.json")
    assert ".isp-jax-" not in str(info.value)


@pytest.mark.parametrize("command", ["simulate", "design"])
def test_an_unwritable_out_is_refused_before_any_work_without_hidden_names(tmp_path, capsys,
                                                                           command):  # fmt: skip
    if not os.path.isdir("/proc/self"):
        pytest.skip("no /proc here")
    words = {**FILE_COMMANDS, **DIR_COMMANDS}[command]
    code, err, out = _run([*words, "--out", "/proc/self/isp_jax_out"], capsys)
    _refused(code, err, "cannot write")
    assert ".isp-jax-" not in err and ".tmp" not in err and "planned" not in out
