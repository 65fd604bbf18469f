"""One progress line on stderr: simulated time of a run, or cases done of a campaign.

:class:`SimulatedTimeProgress` rewrites its line in place (``\\r``) while a run
goes on; :class:`CasesProgress` prints a new line every few seconds (a log a
user can scroll back through). Both stay quiet when disabled, and both take
their clock from :func:`time.perf_counter`.
"""

from __future__ import annotations

import math
import sys
import time as wall
from collections.abc import Callable

__all__ = [
    "CasesProgress",
    "SimulatedTimeProgress",
]


class _Line:
    """At most one line per ``every_s`` of wall time, on stderr."""

    def __init__(self, enabled: bool, every_s: float) -> None:
        self.enabled = enabled
        self.every_s = every_s
        self.t0 = wall.perf_counter()
        self.last = -math.inf
        self.shown = False

    def elapsed_s(self) -> float:
        return wall.perf_counter() - self.t0

    def _due(self, now: float) -> bool:
        return now - self.last >= self.every_s

    def _show(self, text: str, now: float, in_place: bool) -> None:
        self.last = now
        self.shown = True
        if in_place:
            print(f"\r{text}", end="", file=sys.stderr, flush=True)
        else:
            print(text, file=sys.stderr, flush=True)


class SimulatedTimeProgress(_Line):
    """``progress(t_sim_s, duration_s)`` after each chunk of a simulation; ``done()`` at
    the end.

    The line appears once the run has taken ``min_wall_s`` of wall time, is rewritten
    at most every ``every_s`` (and at the end), and says the simulated time, the speed
    in simulated s per wall s and the wall time left.
    """

    def __init__(self, enabled: bool, min_wall_s: float = 2.0, every_s: float = 0.5) -> None:
        super().__init__(enabled, every_s)
        self.min_wall_s = min_wall_s

    def __call__(self, t_sim: float, duration: float) -> None:
        if not self.enabled:
            return
        now = wall.perf_counter()
        el = now - self.t0
        if el < self.min_wall_s or (not self._due(now) and t_sim < duration):
            return
        rate = t_sim / el if el > 0 else 0.0
        eta = (duration - t_sim) / rate if rate > 0 else math.inf
        self._show(f"  simulated {t_sim:7.2f} / {duration:.2f} s  ({rate:4.1f} x real time, "
                   f"{eta:5.0f} s left)", now, in_place=True)

    def done(self) -> None:
        """End the line (if one was shown)."""
        if self.shown:
            print(file=sys.stderr)


class CasesProgress(_Line):
    """``update(failed)`` after each case of a campaign.

    A line reads ``[elapsed s] done/total cases done, r running, f failed, elapsed
    min, ETA min``; :meth:`line` returns it.

    Parameters
    ----------
    total : int
        Cases of the campaign.
    already : int
        Cases done before this run (``--resume``).
    running : callable, optional
        ``running()``: cases running now (e.g. ``Engine.running``).
    quiet : bool
        No output.
    every_s : float
        A line at most this often (and always after the last case), s.
    """

    def __init__(self, total: int, already: int = 0, running: Callable[[], int] | None = None,
                 quiet: bool = False, every_s: float = 2.0) -> None:
        super().__init__(not quiet, every_s)
        self.total = total
        self.already = already
        self.running = running
        self.done = 0
        self.failed = 0

    def line(self) -> str:
        el = self.elapsed_s()
        left = self.total - self.already - self.done
        eta = f"{el / self.done * left / 60:.1f} min" if self.done else "?"
        running = self.running() if self.running is not None else 0
        return (f"[{el:7.1f} s] {self.already + self.done}/{self.total} cases done, "
                f"{running} running, {self.failed} failed, "
                f"elapsed {el / 60:.1f} min, ETA {eta}")

    def update(self, failed: bool, force: bool = False) -> None:
        """One more case done (``failed``: with an error); a line when one is due."""
        self.done += 1
        self.failed += int(failed)
        now = wall.perf_counter()
        if self.enabled and (force or self._due(now) or self.done + self.already == self.total):
            self._show(self.line(), now, in_place=False)
