"""The FMU builder's native code: the generic FMI 2 and FMI 3 binaries of the sensor FMU.

One binary per FMI version, built with the package beside the other native libraries
(``vcs_fmu/_native/fmi2/``, ``fmi3/``, by the one build module :mod:`vcs_fmu.native`),
from the C core's sources and this package's FMI wrappers (``fmu_build/csrc``): generic
in the number of joints (an FMU carries its variable table as a resource), so ``vcs
build-fmu`` packs them with no compiler (:func:`fmu_binary_path`); ``vcs build-fmu
--compile`` compiles them from the staged sources with :func:`fmu_compile_command`.

Imports only the standard library and :mod:`vcs_fmu.native` (the build backend loads
both by path). Run as ``python -m fmu_build.native_binary`` it builds the binaries in
place.
"""

from __future__ import annotations

import hashlib
import platform
import shutil
import sys
from pathlib import Path

from vcs_fmu.native import (
    C_FLAGS,
    CORE,
    GLIBC_COMPAT_HEADER,
    NATIVE_DIR,
    NativeLibraryError,
    build_in_place,
    compile_to,
    require_c_compiler,
    shared_library_suffix,
)

__all__ = [
    "FMI_HEADERS",
    "FMI_VERSIONS",
    "FMU_IDENTIFIER",
    "build_fmu_binary",
    "fmu_binary_file",
    "fmu_binary_path",
    "fmu_compile_command",
    "fmu_portability_flags",
    "stage_fmu_sources",
]

#: The FMU's model identifier (the binary's file name without suffix).
FMU_IDENTIFIER = "VirtualCollisionSensor"
#: Sources of the FMU's model and FMI wrappers (``fmu_build/csrc``), in build order.
FMU_MODEL_SOURCES = ("vcs_model_log.c", "vcs_model_variables.c", "vcs_model_modes.c",
                     "vcs_model_fmu_state.c", "vcs_variables_file.c", "fmi2_functions.c",
                     "fmi3_functions.c")
FMU_MODEL_HEADERS = ("vcs_model.h", "vcs_model_internal.h")
FMU_SRC = Path(__file__).resolve().parent / "csrc"


def _fmi_headers_dir() -> Path:
    """The FMI 2.0 and 3.0 headers that ship with fmpy (``fmpy/c-code``; 2-Clause BSD,
    Modelica Association), found without importing fmpy; a path that does not exist
    when fmpy is not installed (the build then says so)."""
    import importlib.util

    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        return FMU_SRC.parent / "fmpy-is-not-installed" / "c-code"
    return Path(list(spec.submodule_search_locations)[0]) / "c-code"


#: The FMI 2.0 and 3.0 headers the FMU binaries are compiled against.
FMI_HEADERS = _fmi_headers_dir()
FMI_VERSIONS = ("2", "3")
#: The FMU binaries as build targets (``setup.py``): name -> FMI version.
FMI_VERSIONS_BY_NAME = {f"fmi{v}": v for v in FMI_VERSIONS}


def fmu_variables_header(fmi_version: str) -> str:
    """``vcs_variables.h`` of the FMU sources: the build switch, the same for any joints."""
    return ("/* Written by fmu_build: the build switch (2 compiles fmi2_functions.c, 3\n"
            " * fmi3_functions.c); the variables are read from resources/vcs_variables.txt. */\n"
            "#ifndef VCS_VARIABLES_H\n#define VCS_VARIABLES_H\n"
            f"#define FMI_VERSION {int(fmi_version)}\n"
            f'#define VCS_MODEL_IDENTIFIER "{FMU_IDENTIFIER}"\n'
            "#endif /* VCS_VARIABLES_H */\n")


def stage_fmu_sources(sources: str | Path, fmi_version: str) -> list[str]:
    """Copy the FMU's C sources into ``sources`` with their ``vcs_variables.h``; return
    the names of the files (sources first, in build order)."""
    sources = Path(sources)
    sources.mkdir(parents=True, exist_ok=True)
    names = []
    for folder, files in _source_files():
        for name in files:
            shutil.copyfile(folder / name, sources / name)
            names.append(name)
    (sources / "vcs_variables.h").write_text(fmu_variables_header(fmi_version))
    return names


def fmu_portability_flags() -> tuple[str, ...]:
    """Flags that let an FMU binary load beyond the build machine (Linux only).

    - ``-include vcs_glibc_compat.h``: libm symbols bound to versions no newer than
      glibc 2.28 (manylinux_2_28), see that header;
    - ``-Wl,-rpath,$ORIGIN``: the binary's folder is searched for libraries it
      needs (FMI 3.0, section 2.5), stored as DT_RPATH (``--disable-new-dtags``), which
      also covers the libraries those load.
    """
    if platform.system() != "Linux":
        return ()
    return ("-include", GLIBC_COMPAT_HEADER.name, "-Wl,-rpath,$ORIGIN",
            "-Wl,--disable-new-dtags")


def fmu_compile_command(sources: Path, cc: str, out: Path,
                        extra_flags: tuple[str, ...] = ()) -> list[str]:
    """The command that compiles staged FMU ``sources`` into the binary ``out``."""
    files = (*CORE.sources, *FMU_MODEL_SOURCES)
    return [*cc.split(), *C_FLAGS["fmu"], *fmu_portability_flags(), *extra_flags,
            "-I", str(sources), "-I", str(FMI_HEADERS), *(str(sources / f) for f in files),
            "-o", str(out), "-lm"]


def _fmu_hash(fmi_version: str) -> str:
    digest = hashlib.sha256(f"fmi{fmi_version}".encode())
    for folder, files in _source_files():
        for name in files:
            digest.update(name.encode() + b"\0" + (folder / name).read_bytes())
    for header in sorted(FMI_HEADERS.glob("*.h")):
        digest.update(header.read_bytes())
    digest.update(" ".join((*C_FLAGS["fmu"], *fmu_portability_flags())).encode())
    return digest.hexdigest()


def fmu_binary_file(fmi_version: str, folder: str | Path | None = None) -> Path:
    """Where the prebuilt FMU binary for ``fmi_version`` lives (may not exist)."""
    folder = Path(folder) if folder is not None else NATIVE_DIR
    return folder / f"fmi{fmi_version}" / f"{FMU_IDENTIFIER}{shared_library_suffix()}"


def fmu_binary_path(fmi_version: str, folder: str | Path | None = None) -> Path:
    """The prebuilt FMU binary for ``fmi_version``, checked to be current.

    Raises
    ------
    NativeLibraryError
        Missing, or built from other sources than those beside the code.
    """
    path = fmu_binary_file(fmi_version, folder)
    what = f"the FMI {fmi_version} binary of the FMU ({path})"
    fix = ("rebuild it with `pip install .` (a source checkout: `make native`), or build "
           "the FMU from its sources with `vcs build-fmu --compile`")
    if not path.is_file():
        raise NativeLibraryError(f"{what} is missing: {fix}")
    stamp = path.parent / "fmu.sha256"
    if (FMU_SRC / FMU_MODEL_SOURCES[0]).is_file():
        recorded = stamp.read_text().strip() if stamp.is_file() else ""
        if recorded != _fmu_hash(fmi_version):
            raise NativeLibraryError(f"{what} is older than its sources: {fix}")
    return path


def build_fmu_binary(fmi_version: str, out: str | Path | None = None,
                     cc: str | None = None) -> Path:
    """Compile the generic FMU binary for ``fmi_version`` into ``out`` (default its place
    in :data:`NATIVE_DIR`) and record its source hash; return its path."""
    import tempfile

    out = Path(out) if out is not None else fmu_binary_file(fmi_version)
    cc = require_c_compiler("the FMU's binary", cc)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vcs-fmu-binary-") as tmp:
        stage_fmu_sources(Path(tmp), fmi_version)
        compile_to(lambda part: fmu_compile_command(Path(tmp), cc, part), out,
                 "the FMU's binary")
    (out.parent / "fmu.sha256").write_text(_fmu_hash(fmi_version) + "\n")
    return out


def _source_files():
    """(folder, file names) of everything the binary is compiled from: the C core's
    sources and headers (with the glibc compatibility header) and the FMI wrappers."""
    return ((CORE.src_dir, (*CORE.sources, *CORE.headers, GLIBC_COMPAT_HEADER.name)),
            (FMU_SRC, (*FMU_MODEL_SOURCES, *FMU_MODEL_HEADERS)))


def main(argv: list[str] | None = None) -> int:
    """Build the FMI 2 and FMI 3 binaries in place (``make native``)."""
    return build_in_place([lambda v=v: build_fmu_binary(v) for v in FMI_VERSIONS],
                          "fmu_build.native_binary")


if __name__ == "__main__":
    sys.exit(main())
