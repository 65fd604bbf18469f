"""The one build module of the project's native code: compile, hash, cache, load.

Every package owns its native code and declares it here as a :class:`NativeLibrary`
(:func:`register_library`): this package the sensor's C core (``vcs_core``,
``vcs_fmu/csrc``, bound by :mod:`vcs_fmu.ccore`); the testbed its drives
(:mod:`drake_plant.plant.native_library`); the FMU builder its FMI binaries
(:mod:`fmu_build.native_binary`, with the helpers of this module). Plain shared
libraries, not Python extension modules, compiled when the package is built (``pip
install .``, ``pip wheel .``, ``pip install -e .``, or ``make native`` in a source
checkout) and installed in ``vcs_fmu/_native/``.

Nothing is compiled at run time. Beside each library, ``<name>.sha256`` records the
hash of the sources, headers and flags it was built from; :func:`library_path`
compares it with the sources next to the code, so a library older than its sources
(a source checkout after ``git pull``) is reported, not loaded. Every failure of
native code is one error type, :class:`NativeLibraryError`, with a one-line message
naming the library, how to rebuild it, and the way to run without it (``--sensor
python``, the Python reference). ``vcs`` prints it as ``vcs <command>: error: ...``
and exits with status 2. Variants (other flags, sanitizers) compile into a cache
folder keyed by the hash of what they are made from (:func:`compile_cached`).

This module imports only the standard library: the build backend (``setup.py``)
loads it by path to compile the libraries before the package's dependencies exist.
Run as ``python -m vcs_fmu.native`` it builds this package's libraries in place.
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
    "GLIBC_COMPAT_HEADER",
    "LIBRARIES",
    "NATIVE_DIR",
    "NativeLibrary",
    "NativeLibraryError",
    "build_library",
    "cache_dir",
    "compile_cached",
    "compile_command",
    "compile_to",
    "find_c_compiler",
    "glibc_compat_flags",
    "library_path",
    "load_library",
    "register_library",
    "require_c_compiler",
    "shared_library_suffix",
    "source_hash",
]

_PACKAGE = Path(__file__).resolve().parent
#: Folder of the built libraries (inside the package).
NATIVE_DIR = _PACKAGE / "_native"
#: The C core's sources (in ``vcs_fmu/csrc``), one idea each: they are compiled together.
CORE_SOURCES = ("vcs_params.c", "vcs_lowpass.c", "vcs_life.c", "vcs_sensor.c", "vcs_adapt.c",
                "vcs_envelope.c", "vcs_batch.c", "vcs_state.c")
#: Its headers: the public interface and the private layout.
CORE_HEADERS = ("vcs_core.h", "vcs_internal.h")
#: Force-included on Linux in every build of the C code: libm symbols no newer than
#: glibc 2.28 (manylinux_2_28).
GLIBC_COMPAT_HEADER = _PACKAGE / "csrc" / "vcs_glibc_compat.h"

#: The C dialect and the arithmetic of the Python reference (no contraction into
#: FMA, no fast-math): every compilation of the C sources starts with these.
_ARITHMETIC_FLAGS = ("-std=c99", "-ffp-contract=off", "-fno-fast-math")
_WARNING_FLAGS = ("-Wall", "-Wextra")
#: The one place for the C compiler flags, by build: ``core`` the shared libraries
#: of this module, ``fmu`` the FMU's binary (:mod:`fmu_build.native_binary`),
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


#: The project's native libraries, by name: each package registers its own
#: (:func:`register_library`).
LIBRARIES: dict[str, NativeLibrary] = {}


def register_library(lib: NativeLibrary) -> NativeLibrary:
    """Declare a package's native library (by the module that owns its sources); return it.

    Raises
    ------
    ValueError
        Another library of the same name, from other sources, is declared already.
    """
    known = LIBRARIES.get(lib.name)
    if known is not None and known != lib:
        raise ValueError(f"native library {lib.name!r}: declared twice ({known.src_dir}, "
                         f"{lib.src_dir})")
    LIBRARIES[lib.name] = lib
    return lib


#: The sensor's C core.
CORE = register_library(NativeLibrary(
    "vcs_core", _PACKAGE / "csrc", CORE_SOURCES, CORE_HEADERS, "the C core",
    "run the Python reference with --sensor python"))


def cache_dir() -> Path:
    """Folder of compiled variants and other build artefacts: ``$VCS_CCORE_CACHE``, else
    one in the temporary directory."""
    import tempfile

    base = os.environ.get("VCS_CCORE_CACHE")
    if base:
        return Path(base)
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"vcs_fmu-ccore-{uid}"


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


def require_c_compiler(what: str, cc: str | None = None) -> str:
    """``cc``, else :func:`find_c_compiler`; without one, the one error of a missing compiler.

    Raises
    ------
    NativeLibraryError
        ``building <what> needs a C compiler: ...`` (one line).
    """
    cc = cc or find_c_compiler()
    if cc is None:
        raise NativeLibraryError(f"building {what} needs a C compiler: no C compiler found "
                                 "(looked for $CC, cc, gcc, clang); install one (e.g. "
                                 "apt-get install gcc) or set CC")
    return cc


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


def compile_to(command, out: Path, what: str) -> None:
    """Run ``command(part)`` (a compiler command writing ``part``), then rename the part
    to ``out``: a failed or concurrent build never leaves a partial library."""
    part = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    cmd = command(part)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        part.unlink(missing_ok=True)
        raise NativeLibraryError(f"compiling {what} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    os.replace(part, out)


def compile_cached(lib: NativeLibrary, cc: str | None = None, extra_flags: tuple[str, ...] = (),
                   out_dir: str | Path | None = None) -> Path:
    """A variant of ``lib`` (more flags: sanitizers, say) compiled into a cache folder and
    its path: the folder is named from the hash of the sources, headers, compiler and
    flags, and reused when it holds the library already.

    Raises
    ------
    NativeLibraryError
        No C compiler, or the compilation failed (the command and its output).
    """
    cc = require_c_compiler(lib.what, cc)
    flags = (*C_FLAGS["core"], *extra_flags)
    digest = hashlib.sha256()
    for name in (*lib.sources, *lib.headers):
        digest.update((lib.src_dir / name).read_bytes())
    digest.update(" ".join([cc, *flags]).encode())
    folder = (Path(out_dir) if out_dir is not None
              else cache_dir() / f"{lib.name}-{digest.hexdigest()[:16]}")
    out = folder / lib.file_name
    if not out.exists():
        folder.mkdir(parents=True, exist_ok=True)
        compile_to(lambda part: [*cc.split(), *flags, "-I", str(lib.src_dir),
                                 *(str(lib.src_dir / s) for s in lib.sources),
                                 "-o", str(part), "-lm"], out, lib.what)
    return out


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
    cc = require_c_compiler(lib.what, cc)
    out.parent.mkdir(parents=True, exist_ok=True)
    compile_to(lambda part: compile_command(lib, cc, part), out, lib.what)
    (out.parent / f"{lib.name}.sha256").write_text(source_hash(lib) + "\n")
    return out


def build_in_place(builds, prog: str) -> int:
    """Run each of ``builds`` (callables returning a path), printing what was built; the
    first failure prints one error line and returns 1 (``make native``)."""
    for build in builds:
        try:
            path = build()
        except NativeLibraryError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 1
        print(f"built {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Build this package's libraries in place."""
    return build_in_place([lambda: build_library(CORE.name)], "vcs_fmu.native")


if __name__ == "__main__":
    sys.exit(main())
