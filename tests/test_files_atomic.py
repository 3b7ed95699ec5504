"""The one atomic write of imulog (schemas/files.py): temporary names, failure, stale temporaries,
the output-folder check and sha256."""

from __future__ import annotations

import hashlib
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import pytest

from imulog.schemas import files
from imulog.schemas.errors import FolderError, SessionFileError


def _dead_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_write_leaves_the_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "new" / "a.bin"
    seen: list[Path] = []

    def write(temp: Path) -> None:
        seen.append(temp)
        temp.write_bytes(b"complete")

    assert files.write_atomically(target, write) == target
    assert target.read_bytes() == b"complete"
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.bin"]
    (temp,) = seen
    assert temp.parent == target.parent and files.is_temporary(temp.name)
    assert files.writer_pid(temp.name) == os.getpid()


def test_the_temporary_is_readable_by_others_like_any_new_file(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    files.write_bytes_atomically(target, lambda f: f.write(b"x"))
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_failing_write_leaves_the_target_untouched_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    target.write_bytes(b"old")

    def write(f) -> None:
        f.write(b"half")
        raise RuntimeError("the writer failed")

    with pytest.raises(RuntimeError, match="the writer failed"):
        files.write_bytes_atomically(target, write)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]


def test_errors_name_the_target_never_the_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a.mcap"

    def os_error(temp: Path) -> None:
        raise PermissionError(13, f"Permission denied: {temp}", str(temp))

    with pytest.raises(PermissionError) as caught:
        files.write_atomically(target, os_error)
    assert caught.value.filename == str(target) and ".tmp" not in str(caught.value)
    assert caught.value.strerror == f"Permission denied: {target}"

    def session_error(temp: Path) -> None:
        raise SessionFileError(temp, "cannot write: disk full")

    with pytest.raises(SessionFileError) as caught_session:
        files.write_atomically(target, session_error)
    assert str(caught_session.value) == f"{target}: cannot write: disk full"
    assert list(tmp_path.iterdir()) == []


def test_an_error_about_another_file_goes_through_unchanged(tmp_path: Path) -> None:
    other = FileNotFoundError(2, "No such file or directory", "/elsewhere")

    def write(temp: Path) -> None:
        raise other

    with pytest.raises(FileNotFoundError) as caught:
        files.write_atomically(tmp_path / "a.bin", write)
    assert caught.value is other


def test_a_failing_rename_removes_the_temporary(tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.mkdir()  # a folder cannot be replaced by a file
    with pytest.raises(IsADirectoryError) as caught:
        files.write_atomically(target, lambda temp: temp.write_bytes(b"x"))
    assert caught.value.filename == str(target)
    assert [p.name for p in tmp_path.iterdir()] == ["taken"]


def test_two_files_commit_together_or_not_at_all(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    with pytest.raises(RuntimeError), files.AtomicFile(a) as ta, files.AtomicFile(b) as tb:
        ta.write_bytes(b"a")
        tb.write_bytes(b"b")
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []
    with files.AtomicFile(a) as ta, files.AtomicFile(b) as tb:
        ta.write_bytes(b"a")
        tb.write_bytes(b"b")
    assert (a.read_bytes(), b.read_bytes()) == (b"a", b"b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_a_stale_temporary_of_a_dead_writer_is_removed_a_live_ones_is_not(tmp_path: Path) -> None:
    dead = tmp_path / files.temp_name("summary.parquet", pid=_dead_pid())
    live = tmp_path / files.temp_name("summary.parquet")  # this process
    nameless = tmp_path / ".summary.parquet.tmp"  # names no pid
    kept = [tmp_path / "summary.parquet", tmp_path / "notes.tmp"]  # not temporaries
    for p in (dead, live, nameless, *kept):
        p.write_bytes(b"partial")
    assert sorted(files.remove_stale_temporaries(tmp_path)) == sorted([dead, nameless])
    assert sorted(tmp_path.iterdir()) == sorted([live, *kept])


def test_a_temporary_nobody_wrote_to_for_long_is_stale_whatever_its_pid(tmp_path: Path) -> None:
    """A pid can be reused (in a container every run may have the same one)."""
    old = tmp_path / files.temp_name("a.parquet")
    old.write_bytes(b"partial")
    an_hour_ago = time.time() - files.STALE_AFTER_S - 60
    os.utime(old, (an_hour_ago, an_hour_ago))
    assert files.remove_stale_temporaries(tmp_path) == [old]
    assert files.remove_stale_temporaries(tmp_path / "missing") == []


def test_process_alive() -> None:
    assert files.process_alive(os.getpid())
    assert not files.process_alive(_dead_pid())


def test_make_folder_and_its_messages(tmp_path: Path) -> None:
    assert files.make_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert (tmp_path / "new" / "deeper").is_dir()
    files.make_folder(tmp_path / "new")  # there already
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    with pytest.raises(FolderError) as caught:
        files.make_folder(afile)
    assert str(caught.value) == f"{afile}: is a file, not a folder"
    assert caught.value.blocker == str(afile) and caught.value.os_reason == "File exists"
    with pytest.raises(FolderError) as caught:
        files.make_folder(afile / "sub")
    assert str(caught.value) == (
        f"{afile}: is a file, not a folder (the output {afile / 'sub'} would be inside it)"
    )
    with pytest.raises(FolderError) as caught:
        files.make_folder("/proc/x/y")
    assert caught.value.blocker is None
    assert str(caught.value).startswith("/proc/x/y: cannot create the folder (")
    again = pickle.loads(pickle.dumps(caught.value))
    assert str(again) == str(caught.value)


def test_write_atomically_makes_the_folder_or_says_why_not(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    with pytest.raises(FolderError, match="is a file, not a folder"):
        files.write_atomically(afile / "a.bin", lambda temp: temp.write_bytes(b"x"))
    assert afile.read_text() == "not a folder"


def test_sha256(tmp_path: Path) -> None:
    path = tmp_path / "a.bin"
    data = os.urandom(3 * files.HASH_CHUNK + 17)
    path.write_bytes(data)
    assert files.sha256(path) == hashlib.sha256(data).hexdigest()
    assert files.sha256(path, chunk=1000) == hashlib.sha256(data).hexdigest()
