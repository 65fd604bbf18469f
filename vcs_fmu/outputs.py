"""Output folders that appear whole or not at all.

Every command that writes a folder of results (``vcs simulate``, ``vcs replay``, ``vcs evaluate``)
writes into a hidden temporary sibling and renames it into place at the end. An interrupt or an
error leaves the previous contents (or nothing); a finished run never mixes with files of an
earlier one (a 6-joint replay's ``joint2-6.png`` after a 1-joint replay).

A folder that exists is replaced only if it is empty or holds an earlier result of ours
(``result.json`` or :data:`MARKER`); anything else is refused, so ``--out ~`` never deletes a home.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["MARKER", "OutputError", "alongside", "atomic_output_dir", "check_output_file",
           "spare_cores"]

MARKER = ".vcs-output"
_OURS = ("result.json", MARKER)


class OutputError(Exception):
    """An output path that cannot be written, with a one-line reason naming it."""


def _check_parent(parent: Path, shown: Path) -> None:
    for ancestor in (parent, *parent.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise OutputError(f"{shown}: cannot create it, {ancestor} is a file")
            if not os.access(ancestor, os.W_OK | os.X_OK):
                raise OutputError(f"{shown}: cannot write in {ancestor} (permission denied)")
            return


def _check_replaceable(path: Path) -> None:
    if not path.exists():
        return
    if not path.is_dir():
        raise OutputError(f"{path}: exists and is a file, not a folder")
    entries = {p.name for p in path.iterdir()}
    if entries and not entries.intersection(_OURS):
        raise OutputError(f"{path}: folder exists and holds files that are not a vcs result; "
                          "choose an empty or new folder")


@contextlib.contextmanager
def atomic_output_dir(path: str | Path) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``path`` whole.

    Parameters
    ----------
    path : path
        The folder the caller means to write. Its parent is created if missing.

    Yields
    ------
    Path
        An empty folder beside ``path`` to write into. On normal exit it is renamed to ``path``
        (an earlier result there is removed first); on any exception, ``KeyboardInterrupt``
        included, it is deleted and ``path`` is left as it was.

    Raises
    ------
    OutputError
        Before anything is written: the parent cannot be created or written, ``path`` is a file,
        or ``path`` is a folder holding files that are not ours.
    """
    path = Path(path)
    _check_parent(path.parent if str(path.parent) else Path("."), path)
    _check_replaceable(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    except OSError as exc:
        raise OutputError(f"{path}: cannot create ({exc.strerror})") from None
    try:
        yield tmp
        (tmp / MARKER).write_text("complete\n")
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_output_file(path: str | Path) -> Path:
    """Check that a single output file can be written, before the work that makes it.

    Raises
    ------
    OutputError
        ``path`` is a folder, or its parent cannot be created or written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a directory, expected a file name")
    _check_parent(path.parent if str(path.parent) else Path("."), path)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{path}: cannot overwrite (permission denied)")
    return path


def spare_cores() -> int:
    """Cores this process may use beyond its own (0 on one core, or where ``fork`` is not
    available); ``VCS_OUTPUT_JOBS=1`` turns side-by-side writing off."""
    if not hasattr(os, "fork") or os.environ.get("VCS_OUTPUT_JOBS") == "1":
        return 0
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:      # not on Linux
        cores = os.cpu_count() or 1
    return max(0, cores - 1)


@contextlib.contextmanager
def alongside(work: Callable[[], None], enabled: bool = True) -> Iterator[None]:
    """Run ``work()`` in a forked child while the body of the ``with`` runs here.

    For output writing on a second core: the child shares this process's memory
    copy-on-write (nothing is pickled) and writes its own files. At the end of
    the body the child is waited for; its error (any exception) is raised here
    as :class:`OutputError` with its last line. If the body raises (an
    interrupt, an error), the child is killed first. With ``enabled=False`` (or
    no spare core) ``work()`` simply runs here after the body.
    """
    if not enabled or spare_cores() == 0:
        yield
        work()
        return
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:                                    # the child: work, report, leave
        os.close(read_fd)
        code = 0
        try:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            work()
        except BaseException as exc:                # noqa: BLE001 - reported to the parent
            code = 1
            lines = traceback.format_exception_only(type(exc), exc)
            os.write(write_fd, lines[-1].strip().encode()[:4000])
        finally:
            os._exit(code)
    os.close(write_fd)
    try:
        yield
    except BaseException:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(read_fd)
        raise
    with os.fdopen(read_fd, "rb") as pipe:
        message = pipe.read().decode(errors="replace")
    _, status = os.waitpid(pid, 0)
    if status != 0:
        raise OutputError(message or f"output writer ended with status {status}")
