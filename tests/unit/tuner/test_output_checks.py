"""tuner/output.py's checks before the work, and the CLI's one line for a file-system error.
The unwritable places work for root too: a path under a regular file, and /proc."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from tuner import cli
from tuner.errors import UserError
from tuner.output import check_folder, check_writable


@pytest.fixture
def afile(tmp_path) -> Path:
    f = tmp_path / "afile"
    f.write_text("x\n")
    return f


@pytest.mark.parametrize("make, fragment", [
    (lambda t, f: f / "out.toml", "afile is a file, not a folder"),
    (lambda t, f: f / "deeper" / "out.toml", "afile is a file, not a folder"),
    (lambda t, f: Path("/proc/out.toml"), "folder /proc is not writable"),
    (lambda t, f: t / "missing" / "out.toml", "does not exist"),
    (lambda t, f: t, "is a folder, not a file"),
    (lambda t, f: Path("/dev/null"), "is not a regular file"),  # the rename would replace it
])
def test_check_writable_refuses_with_one_line(make, fragment, tmp_path, afile):
    path = make(tmp_path, afile)
    with pytest.raises(UserError, match=fragment) as info:
        check_writable(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_check_writable_accepts_and_leaves_nothing(tmp_path):
    assert check_writable(tmp_path / "new.toml") == tmp_path / "new.toml"
    assert check_writable(tmp_path / "new.csv", (".csv",), "tables")
    assert list(tmp_path.iterdir()) == []  # the probe file is gone, the target not created
    with pytest.raises(UserError, match="tables are written as .csv"):
        check_writable(tmp_path / "new.txt", (".csv",), "tables")


@pytest.mark.parametrize("make, fragment", [
    (lambda t, f: f, "is a file, not a folder"),
    (lambda t, f: f / "sub", "afile is a file, not a folder"),
    (lambda t, f: Path("/proc/sweep/out"), "folder /proc is not writable"),
])
def test_check_folder_refuses(make, fragment, tmp_path, afile):
    with pytest.raises(UserError, match=fragment):
        check_folder(make(tmp_path, afile))


def test_check_folder_creates_nothing(tmp_path):
    assert check_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc, fragment", [
    (PermissionError(errno.EACCES, "Permission denied", "/x/out.toml"),
     "/x/out.toml: Permission denied"),
    (OSError(errno.ENOSPC, "No space left on device", "/x/run.parquet"),
     "/x/run.parquet: No space left on device"),
    (IsADirectoryError(errno.EISDIR, "Is a directory", "/x/dir"), "/x/dir: Is a directory"),
    (OSError(errno.EXDEV, "Invalid cross-device link", "/a", None, "/b"),
     "/a -> /b: Invalid"),
])
def test_a_file_system_error_is_one_line_and_exit_2(exc, fragment, monkeypatch, capsys):
    import tuner.commands.simulate as simulate

    def fails(args):
        raise exc

    monkeypatch.setattr(simulate, "run", fails)
    assert cli.main(["simulate"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tuner simulate: error: ") and fragment in err and "\n" not in err
