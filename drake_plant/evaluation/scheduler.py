"""The worker processes of ``vcs evaluate`` and their progress lines on stderr."""

from __future__ import annotations

import multiprocessing as mp
import sys
import time as wall
from typing import Any

__all__ = ["Scheduler", "log"]


def log(msg: str) -> None:
    """One progress line on stderr."""
    print(msg, file=sys.stderr, flush=True)


class Scheduler:
    """At most ``workers`` tasks at a time; later-added urgent tasks jump the queue."""

    def __init__(self, workers: int):
        self.workers = workers
        ctx = mp.get_context("spawn")
        self.pool = ctx.Pool(workers) if workers > 1 else None
        self.queue: list[tuple[str, Any, tuple]] = []
        self.running: dict[str, Any] = {}
        self.results: dict[str, Any] = {}
        self.t0 = wall.perf_counter()
        self.total = 0

    def add(self, key: str, fn, *args, urgent: bool = False) -> None:
        self.total += 1
        item = (key, fn, args)
        if urgent:
            self.queue.insert(0, item)
        else:
            self.queue.append(item)

    def _start(self, on_done) -> None:
        while self.queue and len(self.running) < max(1, self.workers):
            key, fn, args = self.queue.pop(0)
            log(f"[{wall.perf_counter() - self.t0:6.0f} s] start {key}")
            if self.pool is None:
                self.results[key] = fn(*args)
                self._done(key)
                if on_done:
                    on_done(key, self)
            else:
                self.running[key] = self.pool.apply_async(fn, args)

    def _done(self, key: str) -> None:
        log(f"[{wall.perf_counter() - self.t0:6.0f} s] {len(self.results)}/{self.total} "
            f"tasks done ({key})")

    def run(self, on_done=None) -> dict:
        try:
            while self.queue or self.running:
                self._start(on_done)
                if self.pool is None:
                    continue
                wall.sleep(0.2)
                for key, ar in list(self.running.items()):
                    if ar.ready():
                        self.results[key] = ar.get()
                        del self.running[key]
                        self._done(key)
                        if on_done:
                            on_done(key, self)
        finally:
            if self.pool is not None:
                self.pool.terminate()
                self.pool.join()
        return self.results
