"""The ``vcs`` command line: one entry point, one sub-command per job.

The composition root of the project: the one module that imports every package, each of
which registers its own sub-commands (:func:`vcs_fmu.cli.register`,
:func:`fmu_build.cli.register`, :mod:`drake_plant.cli`). Run as ``vcs`` or ``python -m
vcs_cli``.
"""

from __future__ import annotations

import argparse

from drake_plant.cli import register_evaluation, register_simulate
from fmu_build.cli import register as register_build_fmu
from vcs_fmu import cli as _cli

__all__ = ["REGISTRARS", "build_parser", "main"]

#: Every package's sub-commands, in the order ``vcs --help`` lists them.
REGISTRARS = (register_simulate, register_build_fmu, _cli.register, register_evaluation)


def build_parser() -> argparse.ArgumentParser:
    """The whole ``vcs`` argument parser (what the command-line reference documents)."""
    return _cli.build_parser(REGISTRARS)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``vcs`` console script."""
    return _cli.main(argv, REGISTRARS)
