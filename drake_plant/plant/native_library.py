"""The testbed's native code: the drives' per-step arithmetic (``drake_plant/plant/csrc``).

Declared to the one build module (:mod:`vcs_fmu.native`), which builds it with the
package into ``vcs_fmu/_native/`` and loads it for :mod:`drake_plant.plant.cdrives`.
Imports only the standard library and :mod:`vcs_fmu.native` (the build backend loads
both by path). Run as ``python -m drake_plant.plant.native_library`` it builds the
library in place.
"""

from __future__ import annotations

import sys
from pathlib import Path

from vcs_fmu.native import NativeLibrary, build_in_place, build_library, register_library

__all__ = ["DRIVES"]

#: The drives' shared library.
DRIVES = register_library(NativeLibrary(
    "vcs_drives", Path(__file__).resolve().parent / "csrc", ("vcs_drives.c",),
    ("vcs_drives.h",), "the testbed drives' C code",
    "the drives' numpy reference runs with ArmDrivesAndController(backend='numpy')"))


def main(argv: list[str] | None = None) -> int:
    """Build the drives' library in place (``make native``)."""
    return build_in_place([lambda: build_library(DRIVES.name)],
                          "drake_plant.plant.native_library")


if __name__ == "__main__":
    sys.exit(main())
