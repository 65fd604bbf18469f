"""``vcs build-fmu``: the sub-command of the FMU builder (registered by :mod:`vcs_cli`)."""

from __future__ import annotations

from vcs_fmu.cli import lazy_command

__all__ = ["register"]


def register(sub) -> None:
    """Add ``vcs build-fmu`` to the ``vcs`` sub-parsers."""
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
    p.set_defaults(run=lazy_command("fmu_build.build", "cli_build_fmu"))
