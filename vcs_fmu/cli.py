"""The ``vcs`` command line: one entry point, one sub-command per job.

Each sub-command lives next to the code it drives and is imported only when
used, so ``vcs replay`` does not pay for loading Drake.

Errors a user can fix (a bad file, a bad key, an output that cannot be written)
end a command with one line on stderr, ``vcs COMMAND: error: ...``, and exit
status 2; an interrupt (Ctrl-C) with ``vcs COMMAND: interrupted`` and 130.
"""

from __future__ import annotations

import argparse
import signal
import sys
from importlib import metadata

from vcs_fmu.native import NativeLibraryError
from vcs_fmu.outputs import OutputError

__all__ = [
    "main",
]

#: Exit status of an interrupted command (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130
#: Exit status of a command refused for bad input or an unwritable output.
EXIT_USAGE = 2


def _version() -> str:
    try:
        return metadata.version("vcs-fmu")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vcs", description="Virtual collision sensor tools.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate a scenario with the sensor in the loop")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--sensor", choices=["python", "c", "fmu"], default=None,
                   help="python: the reference; c: the C core (ctypes); fmu: the FMU (fmpy) "
                        "(default: c, built with the package; the same results)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default out/<scenario name>)")
    p.add_argument("--html", action="store_true", help="also write a Meshcat replay page")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when the run is invalid (it did not do what its "
                        "scenario says: result.json validity)")

    p = sub.add_parser("build-fmu", help="package the sensor as an FMI co-simulation FMU")
    p.add_argument("--joints", type=int, default=None, metavar="N",
                   help="joints the FMU is built for (its n_joints, a constant of the FMU); "
                        "default: n_joints of --params if it sets it, else 6")
    p.add_argument("--fmi-version", choices=["2", "3"], default="2",
                   help="FMI standard of the FMU: 2 (FMI 2.0) or 3 (FMI 3.0) "
                        "(default: %(default)s)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="FMU file to write (default VirtualCollisionSensor.fmu)")
    p.add_argument("--params", default=None, metavar="PARAMS.toml",
                   help="sensor parameters (TOML) used as the FMU's start values")
    p.add_argument("--integer-enum-copies", action="store_true",
                   help="also output joint_state_code and adapt_state_code, Integer copies of "
                        "the enumeration outputs joint_state and adapt_state, for importers "
                        "that drop enumerations (libcosim, ecos)")
    p.add_argument("--compile", action="store_true",
                   help="compile the FMU's binary from its sources with the machine's C "
                        "compiler ($CC, cc, gcc, clang) instead of packing the one built "
                        "with the package")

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

    p = sub.add_parser("evaluate", help="run a folder of scenarios and write a report")
    p.add_argument("folder", help="folder of scenario files (the paper's: scenarios/paper)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder: one result per run, report.md (default out/report)")
    p.add_argument("--sensor", choices=["python", "c", "fmu"], default="python",
                   help="sensor of the in-loop runs: python, the reference; c, the C core; "
                        "fmu, the FMU (fmpy); replays run the reference for python, else "
                        "the C core (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local Dask cluster (default: one per core)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running Dask scheduler (tcp://host:8786)")

    p = sub.add_parser("campaign", help="run many variants of a scenario on Dask and score them")
    p.add_argument("campaign", help="campaign file (TOML)")
    p.add_argument("--out", default=None, help="output folder (default out/<campaign name>)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--resume", action="store_true",
                   help="run only the cases the output folder has no results for")
    p.add_argument("--case", type=int, default=None,
                   help="run case K alone, in this process (rerun a worst case)")
    p.add_argument("--tls", action="store_true",
                   help="local cluster: encrypt and authenticate every connection with "
                        "temporary certificates only this process holds")
    p.add_argument("--tls-ca-file", default=None, metavar="FILE",
                   help="TLS: the certificate authority of a tls:// scheduler")
    p.add_argument("--tls-cert", default=None, metavar="FILE",
                   help="TLS: this client's certificate (or certificate and key)")
    p.add_argument("--tls-key", default=None, metavar="FILE", help="TLS: this client's key")
    p.add_argument("--dashboard", default="127.0.0.1:0", metavar="ADDRESS",
                   help="local cluster: where the Dask dashboard listens (default: this "
                        "machine only, a free port; ':8787' serves every interface)")
    return parser


def _run(args: argparse.Namespace) -> int:
    """Run the sub-command ``args.command``; returns its exit status."""
    if args.command == "replay":
        from vcs_fmu.replay import cli_replay

        return cli_replay(args)
    if args.command == "simulate":
        from drake_plant.simulate import cli_simulate

        return cli_simulate(args)
    if args.command == "build-fmu":
        from fmu_build.build import cli_build_fmu

        return cli_build_fmu(args)
    if args.command == "evaluate":
        from drake_plant.evaluation.evaluate import cli_evaluate

        return cli_evaluate(args)
    if args.command == "campaign":
        from drake_plant.evaluation.campaign import cli_campaign

        return cli_campaign(args)
    raise AssertionError(f"unhandled command {args.command}")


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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``vcs`` console script."""
    args = _build_parser().parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
