"""Output folders appear whole or not at all, and bad output paths are refused before any work."""

from __future__ import annotations

import errno
import tempfile

import pytest

from vcs_fmu.outputs import MARKER, OutputError, atomic_output_dir, check_output_file


def test_finished_output_replaces_an_earlier_result_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "result.json").write_text("{}")
    (out / "joint6.png").write_text("stale")
    with atomic_output_dir(out) as tmp:
        assert tmp != out and tmp.parent == out.parent
        (tmp / "result.json").write_text('{"new": 1}')
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "result.json"])
    assert (out / "result.json").read_text() == '{"new": 1}'
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary left


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_interrupted_output_leaves_the_earlier_result(tmp_path, exc):
    out = tmp_path / "run"
    out.mkdir()
    (out / "result.json").write_text("old")
    with pytest.raises(exc), atomic_output_dir(out) as tmp:
        (tmp / "result.json").write_text("half")
        raise exc()
    assert (out / "result.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_interrupted_new_output_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt), atomic_output_dir(tmp_path / "new" / "run") as tmp:
        (tmp / "trace.csv").write_text("t\n0\n")
        raise KeyboardInterrupt
    assert not (tmp_path / "new" / "run").exists()
    assert list((tmp_path / "new").iterdir()) == []


def test_foreign_folder_is_refused_untouched(tmp_path):
    (tmp_path / "thesis.tex").write_text("precious")
    with pytest.raises(OutputError, match="not a vcs result"), atomic_output_dir(tmp_path):
        pass
    assert (tmp_path / "thesis.tex").read_text() == "precious"


def test_output_under_a_file_is_refused(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="is a file"), atomic_output_dir(tmp_path / "f" / "out"):
        pass
    with pytest.raises(OutputError, match="is a file"), atomic_output_dir(tmp_path / "f"):
        pass


def test_unwritable_place_is_one_error(tmp_path, monkeypatch):
    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkdtemp", read_only)
    with pytest.raises(OutputError, match="Read-only file system"), atomic_output_dir(
            tmp_path / "out"):
        pass


def test_output_file_checks(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_output_file(tmp_path)
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match="is a file"):
        check_output_file(tmp_path / "f" / "x.fmu")
    assert check_output_file(tmp_path / "new" / "x.fmu") == tmp_path / "new" / "x.fmu"
