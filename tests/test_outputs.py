"""Output folders appear whole or not at all, and bad output paths are refused before any work."""

from __future__ import annotations

import errno
import os
import tempfile
import time

import pytest

from vcs_fmu.outputs import (
    MARKER,
    OutputError,
    alongside,
    atomic_output_dir,
    check_output_file,
    spare_cores,
)

needs_two_cores = pytest.mark.skipif(spare_cores() == 0, reason="one core or no fork: "
                                     "alongside runs the work in this process")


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


@needs_two_cores
def test_work_alongside_runs_in_another_process_and_is_done_at_the_end(tmp_path):
    seen = tmp_path / "pid"
    with alongside(lambda: seen.write_text(str(os.getpid()))):
        (tmp_path / "mine").write_text("body")
    assert seen.read_text() != str(os.getpid())       # a child wrote it, and it is there
    assert (tmp_path / "mine").read_text() == "body"


@needs_two_cores
def test_an_error_of_the_work_alongside_is_raised_with_its_message(tmp_path):
    def fail():
        raise ValueError(f"{tmp_path}/trace.csv: disk full")

    with pytest.raises(OutputError, match="ValueError: .*trace.csv: disk full"):
        with alongside(fail):
            pass


@needs_two_cores
def test_an_interrupt_of_the_body_stops_the_work_alongside(tmp_path):
    late = tmp_path / "late"

    def slow():
        time.sleep(20)
        late.write_text("too late")

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        with alongside(slow):
            raise KeyboardInterrupt
    assert time.perf_counter() - t0 < 10            # killed, not waited for
    time.sleep(0.2)
    assert not late.exists()


def test_work_alongside_disabled_runs_here_after_the_body(tmp_path):
    order = []
    with alongside(lambda: order.append(("work", os.getpid())), enabled=False):
        order.append(("body", os.getpid()))
    assert order == [("body", os.getpid()), ("work", os.getpid())]
