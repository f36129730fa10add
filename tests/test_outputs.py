"""Result folders are replaced whole, carry a manifest, refuse foreign folders, recover crashes."""

from __future__ import annotations

import hashlib
import json
import os
import stat
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from isp_jax.errors import InputError
from isp_jax.outputs import (
    MANIFEST,
    atomic_write_text,
    check_output_dir,
    json_number,
    recover,
    sibling,
    staged_output_dir,
    strict_json,
)


def _write(out, files, command="fit"):
    with staged_output_dir(out, command=command) as stage:
        for name, text in files.items():
            atomic_write_text(stage / name, text)


def _siblings(out):
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def test_new_result_replaces_the_old_one_whole(tmp_path):
    out = tmp_path / "res"
    _write(out, {"fit.json": "{}", "grid_figure.png": "png"})
    _write(out, {"fit.json": '{"new": 1}'}, command="fit")
    assert sorted(p.name for p in out.iterdir()) == ["fit.json", MANIFEST]
    assert (out / "fit.json").read_text() == '{"new": 1}'
    assert _siblings(out) == []


def test_manifest_names_command_version_files_and_time(tmp_path):
    import isp_jax

    out = tmp_path / "res"
    with staged_output_dir(out, command="sweep") as stage:
        atomic_write_text(stage / "a.txt", "a")
        atomic_write_text(stage / "sub" / "b.txt", "b")
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["command"] == "sweep"
    assert manifest["version"] == isp_jax.__version__
    assert manifest["files"] == ["a.txt", "sub/b.txt"]
    assert manifest["sha256"] == {"a.txt": hashlib.sha256(b"a").hexdigest(),
                                  "sub/b.txt": hashlib.sha256(b"b").hexdigest()}  # fmt: skip
    assert manifest["time"][:2] == "20"


def test_files_and_folder_are_readable_by_others(tmp_path):
    out = tmp_path / "res"
    _write(out, {"fit.json": "{}"})
    for path in (out / "fit.json", out / MANIFEST):
        assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert stat.S_IMODE(out.stat().st_mode) == 0o755


def test_failure_inside_the_body_leaves_the_previous_result(tmp_path):
    out = tmp_path / "res"
    _write(out, {"fit.json": "old"})
    with pytest.raises(RuntimeError), staged_output_dir(out) as stage:
        atomic_write_text(stage / "fit.json", "half")
        raise RuntimeError("crash while writing")
    assert (out / "fit.json").read_text() == "old"
    assert _siblings(out) == []


def test_non_empty_folder_without_manifest_is_refused_untouched(tmp_path):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    with pytest.raises(InputError, match="not an isp-jax result"), staged_output_dir(out):
        pytest.fail("the body must not run")
    assert [p.name for p in out.iterdir()] == ["chapter1.tex"]
    assert _siblings(out) == []


def test_empty_folder_and_missing_parents_are_accepted(tmp_path):
    (tmp_path / "empty").mkdir()
    _write(tmp_path / "empty", {"x": "1"})
    _write(tmp_path / "a" / "b" / "c", {"x": "1"})
    assert (tmp_path / "empty" / MANIFEST).is_file()
    assert (tmp_path / "a" / "b" / "c" / MANIFEST).is_file()


def test_a_file_or_an_unwritable_place_is_refused_before_any_work(tmp_path):
    plain = tmp_path / "file.txt"
    plain.write_text("x")
    with pytest.raises(InputError, match="must be a folder"):
        check_output_dir(plain)
    with pytest.raises(InputError, match="cannot write|not a folder"):
        check_output_dir(plain / "under_a_file")
    if os.path.isdir("/proc/self"):
        with pytest.raises(InputError, match="cannot write"):
            check_output_dir("/proc/self/isp_jax_out")


def test_crash_between_the_two_renames_is_undone_by_the_next_run(tmp_path):
    """The previous result sits in the -old- sibling and DIR is missing: it is put back."""
    out = tmp_path / "res"
    _write(out, {"fit.json": "previous"})
    old = sibling(out, "old")
    os.rename(out, old)  # what a crash right after the first rename leaves
    check_output_dir(out)
    assert (out / "fit.json").read_text() == "previous"
    assert _siblings(out) == []


def test_crash_before_the_old_result_is_deleted_is_cleaned(tmp_path):
    out = tmp_path / "res"
    old = sibling(out, "old")
    _write(old, {"fit.json": "previous"})  # the previous result, renamed aside
    _write(out, {"fit.json": "new"})
    recover(out)
    assert (out / "fit.json").read_text() == "new"
    assert _siblings(out) == []


def test_sigkill_while_writing_leaves_result_and_the_next_run_cleans(tmp_path):
    out = tmp_path / "res"
    _write(out, {"fit.json": "previous"})
    script = textwrap.dedent(
        f"""
        import os, signal
        from isp_jax.outputs import staged_output_dir, atomic_write_text
        with staged_output_dir({str(out)!r}) as stage:
            atomic_write_text(stage / "fit.json", "partial")
            os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, check=False)
    assert proc.returncode == -9
    assert (out / "fit.json").read_text() == "previous"
    assert len(_siblings(out)) == 1  # the killed run's staging folder
    _write(out, {"fit.json": "next"})
    assert (out / "fit.json").read_text() == "next"
    assert _siblings(out) == []


def test_staging_folder_of_a_running_process_is_left_alone(tmp_path):
    out = tmp_path / "res"
    live = out.parent / f".{out.name}.isp-jax-new-{os.getppid()}-abcd1234"
    live.mkdir()
    recover(out)
    assert live.is_dir()


def test_command_comes_from_the_cli_context(tmp_path):
    from isp_jax.outputs import current_command

    token = current_command.set("design")
    try:
        with staged_output_dir(tmp_path / "r") as stage:
            atomic_write_text(stage / "x", "1")
    finally:
        current_command.reset(token)
    assert json.loads((tmp_path / "r" / MANIFEST).read_text())["command"] == "design"


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (None, None),
        (float("nan"), None),
        (float("-inf"), None),
        (1.5, 1.5),
        (3, 3),
        (True, True),
        (np.float32(0.25), 0.25),
        (np.int64(7), 7),
        (np.bool_(False), False),
        (np.float64("nan"), None),
    ],
)
def test_json_number_is_the_one_nan_to_null_rule(value, expected):
    got = json_number(value)
    assert got == expected and type(got) is type(expected)


def test_strict_json_makes_any_result_dict_strict_json():
    obj = {1: np.array([1.0, np.nan]), "t": (np.int32(2), float("inf")), "s": "x", "b": np.True_}
    clean = strict_json(obj)
    assert clean == {"1": [1.0, None], "t": [2, None], "s": "x", "b": True}
    assert json.loads(json.dumps(clean, allow_nan=False)) == clean
