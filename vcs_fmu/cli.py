"""The ``vcs`` command line: one entry point, one sub-command per job.

Each sub-command lives next to the code it drives and is imported only when
used, so ``vcs replay`` does not pay for loading Drake.
"""

from __future__ import annotations

import argparse
import sys

__all__ = [
    "main",
]


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vcs", description="Virtual collision sensor tools.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate a scenario with the sensor in the loop")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--sensor", choices=["python", "c", "fmu"], default="python",
                   help="python: the reference; c: the C core (ctypes); fmu: the FMU (fmpy)")
    p.add_argument("--out", default=None, help="output folder (default out/<scenario name>)")
    p.add_argument("--html", action="store_true", help="also write a Meshcat replay page")
    p.add_argument("--quiet", action="store_true", help="no progress display")

    p = sub.add_parser("build-fmu", help="compile the sensor into an FMI co-simulation FMU")
    p.add_argument("--joints", type=int, default=6)
    p.add_argument("--fmi-version", choices=["2", "3"], default="2")
    p.add_argument("--out", default=None, help="FMU file (default VirtualCollisionSensor.fmu)")
    p.add_argument("--params", default=None,
                   help="sensor parameters (TOML) used as the FMU's start values")

    p = sub.add_parser("replay", help="run the sensor on recorded currents (CSV)")
    p.add_argument("trace", help="CSV with a time column and per-joint currents")
    p.add_argument("--params", default=None, help="sensor parameters (TOML)")
    p.add_argument("--out", default=None, help="output folder (default out/<trace name>)")
    p.add_argument("--time-column", default=None)
    p.add_argument("--measured-prefix", default=None,
                   help="prefix of measured-current columns (joint number appended)")
    p.add_argument("--model-prefix", default=None,
                   help="prefix of model-current columns (joint number appended)")
    p.add_argument("--label-column", default=None)
    p.add_argument("--adapt-column", default=None)
    p.add_argument("--no-plots", action="store_true")

    p = sub.add_parser("evaluate", help="run a folder of scenarios and write a report")
    p.add_argument("folder", help="folder of scenario files")
    p.add_argument("--out", default=None)
    p.add_argument("--sensor", choices=["python", "fmu"], default="python")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``vcs`` console script."""
    args = _build_parser().parse_args(argv)
    try:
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
    except (ValueError, FileNotFoundError) as exc:
        print(f"vcs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vcs {args.command}: interrupted", file=sys.stderr)
        return 130
    raise AssertionError(f"unhandled command {args.command}")


if __name__ == "__main__":
    sys.exit(main())
