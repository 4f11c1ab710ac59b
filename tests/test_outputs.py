"""acrolearn.outputs: the one staged writer of output folders and files."""

from __future__ import annotations

import errno
import json
import os

import pytest

from acrolearn import outputs
from acrolearn.outputs import (
    MANIFEST,
    OutputError,
    check_target,
    claim_folder,
    read_manifest,
    staged_output,
    write_file_atomic,
)


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def _write(folder, files=("a.txt", "sub/b.txt"), overwrite=False):
    with staged_output(folder, "test", overwrite=overwrite) as st:
        for f in files:
            (st / f).parent.mkdir(parents=True, exist_ok=True)
            (st / f).write_text(f)


def test_a_new_folder_gets_a_manifest_and_normal_permissions(tmp_path):
    old = os.umask(0o027)
    try:
        _write(tmp_path / "o")
    finally:
        os.umask(old)
    out = tmp_path / "o"
    m = read_manifest(out)
    assert m["command"] == "test" and m["files"] == ["a.txt", "sub/b.txt"] and "git_commit" in m
    assert out.stat().st_mode & 0o777 == 0o750 and (out / "sub").stat().st_mode & 0o777 == 0o750
    assert (out / "a.txt").stat().st_mode & 0o777 == 0o640
    assert _names(tmp_path) == ["o"]


@pytest.mark.parametrize("content", [{"notes.txt": "x"}, {MANIFEST: "not json"}, {"sub/x": "y"}])
def test_a_folder_acrolearn_did_not_write_is_refused(tmp_path, content):
    out = tmp_path / "o"
    for k, v in content.items():
        (out / k).parent.mkdir(parents=True, exist_ok=True)
        (out / k).write_text(v)
    for ow in (False, True):
        with pytest.raises(OutputError, match="not written by acrolearn"):
            with staged_output(out, "test", overwrite=ow):
                raise AssertionError("not reached")
    assert _names(tmp_path) == ["o"]


def test_overwrite_replaces_only_what_the_manifest_lists(tmp_path):
    out = tmp_path / "o"
    _write(out)
    with pytest.raises(OutputError, match="--overwrite"):
        check_target(out)
    assert check_target(out, overwrite=True) == out.resolve()
    with staged_output(out, "test", overwrite=True) as st:
        (st / "c.txt").write_text("new")
    assert read_manifest(out)["files"] == ["c.txt"] and not (out / "a.txt").exists()
    (out / "sub").mkdir()
    (out / "sub" / "mine.txt").write_text("x")
    with pytest.raises(OutputError, match="'sub', which acrolearn did not write"):
        check_target(out, overwrite=True)


def test_a_folder_that_holds_a_protected_file_is_refused(tmp_path):
    (tmp_path / "d").mkdir()
    db = tmp_path / "d" / "r.duckdb"
    for target in (tmp_path / "d", tmp_path):
        with pytest.raises(OutputError, match="which this command uses"):
            check_target(target, overwrite=True, protect=[db, None])
    assert check_target(tmp_path / "e", protect=[db]) == (tmp_path / "e").resolve()


def test_an_exception_removes_the_stage_and_keeps_the_earlier_folder(tmp_path):
    out = tmp_path / "o"
    _write(out)
    before = read_manifest(out)
    for exc in (OSError(errno.ENOSPC, "No space left on device"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with staged_output(out, "test", overwrite=True) as st:
                (st / "half").write_text("x")
                raise exc
        assert read_manifest(out) == before and _names(tmp_path) == ["o"]


def test_a_failed_rename_puts_the_earlier_folder_back(tmp_path, monkeypatch):
    out = tmp_path / "o"
    _write(out)
    before = read_manifest(out)
    real = os.replace

    def fails(which):
        def replace(a, b):
            if which(os.fspath(a)):
                raise OSError(errno.EXDEV, "Invalid cross-device link")
            return real(a, b)
        return replace

    # the new folder into place; the earlier one aside
    for which in (lambda a: os.path.basename(a).startswith(".o.stage-"), lambda a: a == str(out.resolve())):
        monkeypatch.setattr(outputs.os, "replace", fails(which))
        with pytest.raises(OSError):
            _write(out, overwrite=True)
        monkeypatch.setattr(outputs.os, "replace", real)
        assert read_manifest(out) == before and _names(tmp_path) == ["o"]


def test_state_says_whether_the_folder_was_written(tmp_path, monkeypatch):
    st = {}
    with staged_output(tmp_path / "a", "test", state=st):
        pass
    assert st == {"written": True}
    st = {}

    def kbi(*a):
        raise KeyboardInterrupt

    monkeypatch.setattr(outputs, "_move_into_place", kbi)
    with pytest.raises(KeyboardInterrupt):
        with staged_output(tmp_path / "b", "test", state=st):
            pass
    assert st == {} and _names(tmp_path) == ["a"]


def test_the_target_is_checked_again_before_the_move(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(OutputError, match="not written by acrolearn"):
        with staged_output(out, "test"):
            out.mkdir()
            (out / "appeared.txt").write_text("meanwhile")
    assert _names(out) == ["appeared.txt"] and _names(tmp_path) == ["o"]


def test_claim_folder_resumes_only_the_same_command_and_settings(tmp_path):
    out = tmp_path / "live"
    assert claim_folder(out, "rig learn", {"episodes": 3}) is False
    (out / "steps.log").write_text("1\n")
    outputs.update_manifest(out)
    assert claim_folder(out, "rig learn", {"episodes": 3}) is True
    with pytest.raises(OutputError, match="episodes"):
        claim_folder(out, "rig learn", {"episodes": 4})
    with pytest.raises(OutputError, match="rig learn"):
        claim_folder(out, "train", {"episodes": 3})
    assert json.loads((out / MANIFEST).read_text())["files"] == ["steps.log"]


def test_write_file_atomic_keeps_the_old_file_on_failure(tmp_path, monkeypatch):
    p = tmp_path / "p.h"
    write_file_atomic(p, "old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError):
        write_file_atomic(p, "new")
    assert p.read_text() == "old" and _names(tmp_path) == ["p.h"]


def test_a_place_that_cannot_be_written_is_refused_before_any_work(tmp_path, monkeypatch):
    # a permission test alone passes for root: /proc takes no new folder for anyone
    if os.path.isdir("/proc") and os.path.ismount("/proc"):
        with pytest.raises(OutputError, match=r"--out: cannot write to /proc \("):
            check_target("/proc/acrolearn-no-such/o")
    ro = tmp_path / "ro"
    ro.mkdir()

    def refuse(prefix="", dir=None):
        raise PermissionError(errno.EACCES, "Permission denied", str(dir))

    monkeypatch.setattr(outputs.tempfile, "mkdtemp", refuse)  # a read-only folder, for a user who is not root
    with pytest.raises(OutputError, match=r"--results: cannot write to .*ro \(Permission denied\)"):
        check_target(ro / "new" / "o", option="--results")
    monkeypatch.undo()
    assert check_target(ro / "new" / "o") == (ro / "new" / "o").resolve()
    assert _names(ro) == [] and _names(tmp_path) == ["ro"]  # the check leaves nothing behind
