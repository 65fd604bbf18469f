"""The ``vcs`` command line's machinery, and the sensor package's own sub-command.

Each package registers its sub-commands (:func:`register` here: ``vcs replay``;
:func:`fmu_build.cli.register`: ``vcs build-fmu``; :mod:`drake_plant.cli`: ``vcs
simulate``, ``vcs evaluate``, ``vcs campaign``); the ``vcs`` entry point,
:mod:`vcs_cli`, is the one place that knows them all. A sub-command's code is imported
only when it runs, so ``vcs replay`` does not pay for loading Drake.

Errors a user can fix (a bad file, a bad key, an output that cannot be written)
end a command with one line on stderr, ``vcs COMMAND: error: ...``, and exit
status 2; an interrupt (Ctrl-C) with ``vcs COMMAND: interrupted`` and 130.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Callable, Sequence
from importlib import metadata

from vcs_fmu.native import NativeLibraryError
from vcs_fmu.outputs import OutputError

__all__ = [
    "build_parser",
    "lazy_command",
    "main",
    "register",
]

#: A package's registrar: adds its sub-commands to the ``vcs`` sub-parsers.
Registrar = Callable[[argparse._SubParsersAction], None]

#: Exit status of an interrupted command (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130
#: Exit status of a command refused for bad input or an unwritable output.
EXIT_USAGE = 2


def _version() -> str:
    try:
        return metadata.version("vcs-fmu")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def lazy_command(module: str, function: str) -> Callable[[argparse.Namespace], int]:
    """The runner of a sub-command: ``module.function(args)``, imported when it runs."""
    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(module), function)(args)
    run.__qualname__ = f"{module}.{function}"
    return run


def register(sub) -> None:
    """Add ``vcs replay`` (the sensor on a recorded log) to the ``vcs`` sub-parsers."""
    p = sub.add_parser("replay", help="run the sensor on recorded currents (CSV or Parquet)",
                       description="Run the sensor on a recorded log, streaming: result.json, "
                       "the trace and one plot per joint in the output folder.")
    p.add_argument("trace", metavar="LOG",
                   help="CSV (header row) or Parquet (.parquet) log with a time column and "
                   "per-joint measured and model currents")
    p.add_argument("--params", default=None,
                   help="sensor parameters (TOML); default SensorParams() with the log's "
                   "joint count and sampling period")
    p.add_argument("--out", default=None,
                   help="output folder, replaced whole when the replay ends "
                   "(default out/<log name>)")
    p.add_argument("--sensor", choices=["c", "python"], default="c",
                   help="c: the C core (default, fast); python: the reference "
                   "(the same result.json)")
    p.add_argument("--trace", dest="trace_format", choices=["none", "csv", "parquet"],
                   default=None,
                   help="trace file of every input and output (default: parquet for logs "
                   "over a million rows, csv otherwise)")
    p.add_argument("--time-column", default=None,
                   help="name of the time column in s (default: time, t or timestamp)")
    p.add_argument("--measured-prefix", default=None,
                   help="prefix of measured-current columns (joint number appended)")
    p.add_argument("--model-prefix", default=None,
                   help="prefix of model-current columns (joint number appended)")
    p.add_argument("--label-column", default=None,
                   help="ground-truth column, 1 while a real collision lasts; detections "
                   "are scored against it (default: label or collision_label if present)")
    p.add_argument("--adapt-column", default=None,
                   help="adaptation request column, 0/1; its rising edge starts Init and "
                   "Learning (default: adapt_request if present)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots (faster)")
    p.set_defaults(run=lazy_command("vcs_fmu.replay", "cli_replay"))


def build_parser(registrars: Sequence[Registrar]) -> argparse.ArgumentParser:
    """The ``vcs`` parser with the sub-commands of ``registrars``, in their order."""
    parser = argparse.ArgumentParser(prog="vcs", description="Virtual collision sensor tools.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in registrars:
        add(sub)
    return parser


def _run(args: argparse.Namespace) -> int:
    """Run the sub-command ``args.command``; returns its exit status."""
    return args.run(args)


class _Interrupts:
    """SIGINT as ``KeyboardInterrupt``, never lost in a finalizer.

    Python ignores (prints and drops) an exception raised inside ``__del__``, so
    an interrupt arriving while a finalizer runs (``vcs_fmu.ccore.CSensor.__del__``
    frees a C sensor whenever one is dropped; any library's may run) would be
    swallowed and the command would go on. The handler does not raise inside a
    ``__del__`` frame: it delivers the interrupt again 10 ms later (SIGALRM),
    outside the finalizer. And an interrupt that was seen makes the exit status
    130, whatever happened after it (a library that catches ``KeyboardInterrupt``
    and returns).
    """

    def __init__(self) -> None:
        self.seen = False
        self._old: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:
        self.seen = True
        if frame is not None and frame.f_code.co_name == "__del__" \
                and hasattr(signal, "setitimer"):
            signal.setitimer(signal.ITIMER_REAL, 0.01)
            return
        raise KeyboardInterrupt

    def __enter__(self) -> _Interrupts:
        try:
            self._old[signal.SIGINT] = signal.signal(signal.SIGINT, self._handler)
            if hasattr(signal, "SIGALRM"):
                self._old[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._handler)
        except ValueError:  # not the main thread (main() called from a worker): leave it
            pass
        return self

    def __exit__(self, *exc) -> None:
        if hasattr(signal, "setitimer"):
            try:
                signal.setitimer(signal.ITIMER_REAL, 0)
            except ValueError:
                pass
        for signum, old in self._old.items():
            signal.signal(signum, old)


def main(argv: list[str] | None = None,
         registrars: Sequence[Registrar] | None = None) -> int:
    """Parse ``argv`` and run the sub-command; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Default ``sys.argv[1:]``.
    registrars : sequence of callables, optional
        The packages' sub-commands (default: this package's alone; the ``vcs`` console
        script passes every package's, :func:`vcs_cli.main`).
    """
    args = build_parser(registrars if registrars is not None else (register,)).parse_args(argv)
    name = f"vcs {args.command}"
    with _Interrupts() as interrupts:
        try:
            status = _run(args)
        except KeyboardInterrupt:
            status = None
        except (ValueError, OutputError, NativeLibraryError) as exc:
            # ScenarioError is a ValueError; NativeLibraryError: a library missing or stale
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"{name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return EXIT_USAGE
    if status is None or interrupts.seen:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return status
