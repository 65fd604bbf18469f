"""The package's native libraries: where they live, how they are built, how they load.

Two plain shared libraries (not Python extension modules) are compiled when the
package is built (``pip install .``, ``pip wheel .``, ``pip install -e .``, or
``make native`` in a source checkout) and installed in ``vcs_fmu/_native/``:

- ``vcs_core``: the sensor's C core (``vcs_fmu/csrc``), bound by :mod:`vcs_fmu.ccore`;
- ``vcs_drives``: the testbed drives' per-step arithmetic
  (``drake_plant/plant/csrc``), bound by :mod:`drake_plant.plant.cdrives`.

Nothing is compiled at run time. Beside each library, ``<name>.sha256`` records the
hash of the sources, headers and flags it was built from; :func:`library_path`
compares it with the sources next to the code, so a library older than its sources
(a source checkout after ``git pull``) is reported, not loaded. A missing or stale
library is one policy everywhere: :class:`NativeLibraryError`, a one-line message
naming the library, how to rebuild it, and the way to run without it
(``--sensor python``, the Python reference). ``vcs`` prints it as
``vcs <command>: error: ...`` and exits with status 2.

The FMU's binaries are built with them, one for FMI 2 and one for FMI 3
(``vcs_fmu/_native/fmi2/``, ``fmi3/``): generic in the number of joints (an FMU
carries its variable table as a resource), so ``vcs build-fmu`` packs them with
no compiler (:func:`fmu_binary_path`).

This module imports only the standard library: the build backend (``setup.py``)
loads it by path to compile the libraries before the package's dependencies exist.
Run as ``python -m vcs_fmu.native`` it builds the libraries in place (what
``make native`` does).
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = [
    "C_FLAGS",
    "CORE_HEADERS",
    "CORE_SOURCES",
    "LIBRARIES",
    "NATIVE_DIR",
    "NativeLibrary",
    "NativeLibraryError",
    "build_fmu_binary",
    "build_library",
    "compile_command",
    "find_c_compiler",
    "fmu_binary_path",
    "fmu_compile_command",
    "stage_fmu_sources",
    "glibc_compat_flags",
    "library_path",
    "load_library",
    "shared_library_suffix",
    "source_hash",
]

_PACKAGE = Path(__file__).resolve().parent
_ROOT = _PACKAGE.parent
#: Folder of the built libraries (inside the package).
NATIVE_DIR = _PACKAGE / "_native"
#: The C core's sources (in ``vcs_fmu/csrc``), one idea each: they are compiled together.
CORE_SOURCES = ("vcs_params.c", "vcs_lowpass.c", "vcs_life.c", "vcs_sensor.c", "vcs_adapt.c",
                "vcs_envelope.c", "vcs_batch.c", "vcs_state.c")
#: Its headers: the public interface and the private layout.
CORE_HEADERS = ("vcs_core.h", "vcs_internal.h")
#: Force-included on Linux: libm symbols no newer than glibc 2.28 (manylinux_2_28).
GLIBC_COMPAT_HEADER = _ROOT / "fmu_build" / "csrc" / "vcs_glibc_compat.h"

#: The C dialect and the arithmetic of the Python reference (no contraction into
#: FMA, no fast-math): every compilation of the C sources starts with these.
_ARITHMETIC_FLAGS = ("-std=c99", "-ffp-contract=off", "-fno-fast-math")
_WARNING_FLAGS = ("-Wall", "-Wextra")
#: The one place for the C compiler flags, by build: ``core`` the shared libraries
#: of this module, ``fmu`` the FMU's binary (:mod:`fmu_build.build`),
#: ``sanitize`` the C test programs under AddressSanitizer and UBSan.
C_FLAGS = {
    "core": (*_ARITHMETIC_FLAGS, "-O2", "-fPIC", "-shared"),
    "fmu": (*_ARITHMETIC_FLAGS, "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
            *_WARNING_FLAGS),
    "sanitize": (*_ARITHMETIC_FLAGS, "-O1", "-g", "-fno-omit-frame-pointer", *_WARNING_FLAGS,
                 "-Werror", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"),
}


class NativeLibraryError(RuntimeError):
    """A native library of the package is missing, stale or does not load (one line)."""


@dataclasses.dataclass(frozen=True)
class NativeLibrary:
    """One shared library of the package: its name, sources and what it is for."""

    name: str
    src_dir: Path
    sources: tuple[str, ...]
    headers: tuple[str, ...]
    what: str
    without: str

    @property
    def file_name(self) -> str:
        return f"lib{self.name}{shared_library_suffix()}"


#: The package's native libraries, by name.
LIBRARIES = {
    "vcs_core": NativeLibrary(
        "vcs_core", _PACKAGE / "csrc", CORE_SOURCES, CORE_HEADERS, "the C core",
        "run the Python reference with --sensor python"),
    "vcs_drives": NativeLibrary(
        "vcs_drives", _ROOT / "drake_plant" / "plant" / "csrc", ("vcs_drives.c",),
        ("vcs_drives.h",), "the testbed drives' C code",
        "the drives' numpy reference runs with ArmDrivesAndController(backend='numpy')"),
}


#: The FMU's model identifier (the binary's file name without suffix).
FMU_IDENTIFIER = "VirtualCollisionSensor"
#: Sources of the FMU's model and FMI wrappers (``fmu_build/csrc``), in build order.
FMU_MODEL_SOURCES = ("vcs_model_log.c", "vcs_model_variables.c", "vcs_model_modes.c",
                     "vcs_model_fmu_state.c", "vcs_variables_file.c", "fmi2_functions.c",
                     "fmi3_functions.c")
FMU_MODEL_HEADERS = ("vcs_model.h", "vcs_model_internal.h", "vcs_glibc_compat.h")
FMU_SRC = _ROOT / "fmu_build" / "csrc"


def _fmi_headers_dir() -> Path:
    """The FMI 2.0 and 3.0 headers that ship with fmpy (``fmpy/c-code``; 2-Clause BSD,
    Modelica Association), found without importing fmpy; a path that does not exist
    when fmpy is not installed (the build then says so)."""
    import importlib.util

    spec = importlib.util.find_spec("fmpy")
    if spec is None or not spec.submodule_search_locations:
        return _ROOT / "fmpy-is-not-installed" / "c-code"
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
    core = LIBRARIES["vcs_core"]
    names = []
    for folder, files in ((core.src_dir, (*core.sources, *core.headers)),
                          (FMU_SRC, (*FMU_MODEL_SOURCES, *FMU_MODEL_HEADERS))):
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
    files = (*LIBRARIES["vcs_core"].sources, *FMU_MODEL_SOURCES)
    return [*cc.split(), *C_FLAGS["fmu"], *fmu_portability_flags(), *extra_flags,
            "-I", str(sources), "-I", str(FMI_HEADERS), *(str(sources / f) for f in files),
            "-o", str(out), "-lm"]


def _fmu_hash(fmi_version: str) -> str:
    digest = hashlib.sha256(f"fmi{fmi_version}".encode())
    core = LIBRARIES["vcs_core"]
    for folder, files in ((core.src_dir, (*core.sources, *core.headers)),
                          (FMU_SRC, (*FMU_MODEL_SOURCES, *FMU_MODEL_HEADERS))):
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
    cc = cc or find_c_compiler()
    if cc is None:
        raise NativeLibraryError("building the FMU's binary needs a C compiler: set $CC or "
                                 "install cc, gcc or clang")
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vcs-fmu-binary-") as tmp:
        stage_fmu_sources(Path(tmp), fmi_version)
        _compile(lambda part: fmu_compile_command(Path(tmp), cc, part), out,
                 "the FMU's binary")
    (out.parent / "fmu.sha256").write_text(_fmu_hash(fmi_version) + "\n")
    return out


def shared_library_suffix() -> str:
    """``.dll`` on Windows, ``.dylib`` on macOS, ``.so`` elsewhere."""
    return {"Windows": ".dll", "Darwin": ".dylib"}.get(platform.system(), ".so")


def find_c_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else ``cc``, ``gcc`` or ``clang`` on PATH."""
    env = os.environ.get("CC")
    if env:
        found = shutil.which(env.split()[0])
        return env if found else None
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


def glibc_compat_flags(header: str | Path = GLIBC_COMPAT_HEADER) -> tuple[str, ...]:
    """``-include <header>`` on Linux (libm bound to glibc 2.28 versions), else nothing."""
    return ("-include", str(header)) if platform.system() == "Linux" else ()


def _flags() -> list[str]:
    return [*C_FLAGS["core"], *glibc_compat_flags()]


def source_hash(lib: NativeLibrary) -> str:
    """SHA-256 of the library's sources, headers and compiler flags."""
    digest = hashlib.sha256()
    for name in (*lib.sources, *lib.headers):
        digest.update(name.encode() + b"\0" + (lib.src_dir / name).read_bytes())
    digest.update(" ".join(C_FLAGS["core"]).encode())
    return digest.hexdigest()


def _error(lib: NativeLibrary, path: Path, problem: str) -> NativeLibraryError:
    return NativeLibraryError(
        f"{lib.what} ({path}) {problem}: rebuild it with `pip install .` (a source "
        f"checkout: `make native` or `make venv`), or {lib.without}")


def library_path(name: str, directory: str | Path | None = None) -> Path:
    """The built library ``name`` (a key of :data:`LIBRARIES`), checked to be current.

    Raises
    ------
    NativeLibraryError
        The library is missing, or was built from other sources than those beside
        the code (a source checkout changed since the build).
    """
    lib = LIBRARIES[name]
    folder = Path(directory) if directory is not None else NATIVE_DIR
    path = folder / lib.file_name
    if not path.is_file():
        raise _error(lib, path, "is missing")
    stamp = folder / f"{lib.name}.sha256"
    sources_here = all((lib.src_dir / s).is_file() for s in (*lib.sources, *lib.headers))
    if sources_here:
        recorded = stamp.read_text().strip() if stamp.is_file() else ""
        if recorded != source_hash(lib):
            raise _error(lib, path, "is older than its sources")
    return path


def load_library(name: str, path: str | Path | None = None) -> ctypes.CDLL:
    """``ctypes.CDLL`` of library ``name`` (default: :func:`library_path`), or a
    :class:`NativeLibraryError` if it does not load."""
    path = Path(path) if path is not None else library_path(name)
    try:
        return ctypes.CDLL(str(path))
    except OSError as exc:
        raise _error(LIBRARIES[name], path, f"does not load ({exc})") from None


def compile_command(lib: NativeLibrary, cc: str, out: Path) -> list[str]:
    """The compiler command that builds ``lib`` into ``out``."""
    return [*cc.split(), *_flags(), "-I", str(lib.src_dir),
            *(str(lib.src_dir / s) for s in lib.sources), "-o", str(out), "-lm"]


def _compile(command, out: Path, what: str) -> None:
    """Run ``command(part)`` (a compiler command writing ``part``), then rename the part
    to ``out``: a failed or concurrent build never leaves a partial library."""
    part = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    cmd = command(part)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        part.unlink(missing_ok=True)
        raise NativeLibraryError(f"compiling {what} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    os.replace(part, out)


def build_library(name: str, out: str | Path | None = None, cc: str | None = None) -> Path:
    """Compile library ``name`` into ``out`` (default its place in :data:`NATIVE_DIR`)
    and write its source hash beside it; return the library's path.

    Raises
    ------
    NativeLibraryError
        No C compiler, or the compilation failed (with the command and its output).
    """
    lib = LIBRARIES[name]
    out = Path(out) if out is not None else NATIVE_DIR / lib.file_name
    cc = cc or find_c_compiler()
    if cc is None:
        raise NativeLibraryError(f"building {lib.what} needs a C compiler: set $CC or "
                                 "install cc, gcc or clang")
    out.parent.mkdir(parents=True, exist_ok=True)
    _compile(lambda part: compile_command(lib, cc, part), out, lib.what)
    (out.parent / f"{lib.name}.sha256").write_text(source_hash(lib) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    """Build every library of :data:`LIBRARIES` and the FMU binaries in place
    (``make native``)."""
    builds = [lambda name=name: build_library(name) for name in LIBRARIES]
    builds += [lambda v=v: build_fmu_binary(v) for v in FMI_VERSIONS]
    for build in builds:
        try:
            path = build()
        except NativeLibraryError as exc:
            print(f"vcs_fmu.native: error: {exc}", file=sys.stderr)
            return 1
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
