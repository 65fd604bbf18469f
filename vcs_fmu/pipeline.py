"""Stages of a streamed run on threads: reading ahead, and writing behind.

``vcs replay`` reads a log, runs the sensor and writes the trace block after
block. pyarrow's CSV and Parquet readers, the C core (called through ctypes)
and pyarrow's Parquet and CSV writers release the GIL while they work, so the
three stages run on different cores at once: :func:`prefetch` reads the next
blocks in a thread while the sensor runs on the caller's, and
:class:`BackgroundWriter` writes finished blocks in another. Each holds at
most ``depth`` blocks in flight, so memory does not grow with the length of
the log, and each hands an exception raised in its thread to the caller,
unchanged, at its next call.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["BackgroundWriter", "prefetch"]

_END = object()
#: How often (s) a blocked thread looks whether its consumer has stopped.
_POLL_S = 0.1


def _put(q: queue.Queue, item, stop: threading.Event) -> bool:
    """Put ``item`` unless ``stop`` is set first; returns whether it was put."""
    while not stop.is_set():
        try:
            q.put(item, timeout=_POLL_S)
            return True
        except queue.Full:
            continue
    return False


def prefetch(items: Iterable, depth: int = 2) -> Iterator:
    """The items of ``items``, produced by a thread up to ``depth`` ahead of the consumer.

    The same items in the same order as iterating ``items``; an exception the
    iteration raises is raised here, at the item where it happened. Closing
    the returned generator early stops the thread (after the item it is
    producing) and closes ``items``.
    """
    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    it = iter(items)

    def produce() -> None:
        try:
            for item in it:
                if not _put(q, (True, item), stop):
                    return
            _put(q, (True, _END), stop)
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            _put(q, (False, exc), stop)

    thread = threading.Thread(target=produce, name="vcs-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            ok, item = q.get()
            if not ok:
                raise item
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        thread.join()
        close = getattr(it, "close", None)
        if close is not None:
            close()


class BackgroundWriter:
    """Calls of ``write(*args)`` in a thread, in the order submitted.

    After a call of ``write`` failed, the later ones are skipped (their
    ``done`` still runs) and the next :meth:`submit` or :meth:`close` raises
    its exception.

    Parameters
    ----------
    write : callable
        Called with the arguments of each :meth:`submit`.
    depth : int
        Submitted calls waiting at most; :meth:`submit` blocks beyond.
    """

    def __init__(self, write: Callable[..., Any], depth: int = 2) -> None:
        self._write = write
        self._q: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._error: BaseException | None = None
        self._failed = False
        self._thread = threading.Thread(target=self._work, name="vcs-writer", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            job = self._q.get()
            if job is _END:
                return
            args, done = job
            try:
                if not self._failed:
                    self._write(*args)
            except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread
                self._failed = True
                self._error = exc
            finally:
                if done is not None:
                    done()

    def _raise(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    def submit(self, *args, done: Callable[[], None] | None = None) -> None:
        """Queue ``write(*args)``; ``done()`` runs after it (also when it failed)."""
        self._raise()
        self._q.put((args, done))

    def close(self) -> None:
        """Wait for every submitted call; raise the exception of a failed one."""
        if self._thread.is_alive():
            self._q.put(_END)
            self._thread.join()
        self._raise()
