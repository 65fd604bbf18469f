"""Build backend hook: compile the package's native libraries (``vcs_fmu/native.py``).

The C core and the drives' library (plain shared libraries loaded with ctypes,
not Python extension modules) and the FMU's FMI 2 and FMI 3 binaries are declared
as extensions so setuptools builds a platform wheel and ``pip install -e .``
builds them in place. The compile commands and flags are those
of ``vcs_fmu/native.py`` (loaded by path: the package's dependencies are not
installed at build time).
"""

import importlib.util
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent


def _load(name: str, path: Path):
    """A module of ours by path, under its own name (the package's dependencies are not
    installed at build time; these modules import only the standard library and the
    build module)."""
    spec = importlib.util.spec_from_file_location(name, HERE / path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module          # dataclasses and `from vcs_fmu.native import`
    spec.loader.exec_module(module)     # look their module up there
    return module


# The one build module, then each package's declaration of its native code.
native = _load("vcs_fmu.native", Path("vcs_fmu", "native.py"))
_load("drake_plant.plant.native_library", Path("drake_plant", "plant", "native_library.py"))
fmu_binary = _load("fmu_build.native_binary", Path("fmu_build", "native_binary.py"))


class BuildNative(build_ext):
    """Compile each library with :func:`vcs_fmu.native.build_library`."""

    def get_ext_filename(self, fullname):
        package, _, name = fullname.rpartition(".")
        if name in fmu_binary.FMI_VERSIONS_BY_NAME:
            path = fmu_binary.fmu_binary_file(fmu_binary.FMI_VERSIONS_BY_NAME[name], Path())
        else:
            path = Path(native.LIBRARIES[name].file_name)
        return str(Path(*package.split(".")) / path)

    def build_extension(self, ext):
        name = ext.name.rpartition(".")[2]
        out = Path(self.get_ext_fullpath(ext.name))
        if name in fmu_binary.FMI_VERSIONS_BY_NAME:
            fmu_binary.build_fmu_binary(fmu_binary.FMI_VERSIONS_BY_NAME[name], out)
            stamp = out.parent / "fmu.sha256"
        else:
            native.build_library(name, out)
            stamp = out.parent / f"{name}.sha256"
        # the source hash beside the library, installed with it
        self._stamps = getattr(self, "_stamps", []) + [(stamp, out)]

    def _get_inplace_equivalent(self, build_py, ext):
        # setuptools keeps only the file's base name in place; the FMU binaries of the two
        # FMI versions share one name in their own folders (fmi2/, fmi3/)
        fullname = self.get_ext_fullname(ext.name)
        filename = self.get_ext_filename(fullname)
        package = fullname.rpartition(".")[0]
        package_dir = Path(build_py.get_package_dir(package))
        inplace = package_dir / Path(filename).relative_to(Path(*package.split(".")))
        return str(inplace), str(Path(self.build_lib) / filename)

    def copy_extensions_to_source(self):
        build_py = self.get_finalized_command("build_py")
        native_dir = Path(build_py.get_package_dir("vcs_fmu._native"))
        for ext in self.extensions:          # a clean checkout has no vcs_fmu/_native yet
            Path(self._get_inplace_equivalent(build_py, ext)[0]).parent.mkdir(
                parents=True, exist_ok=True)
        super().copy_extensions_to_source()
        build_dir = Path(self.build_lib) / "vcs_fmu" / "_native"
        for stamp, _lib in getattr(self, "_stamps", []):
            if not stamp.is_relative_to(build_dir):     # built in place already
                continue
            dest = native_dir / stamp.relative_to(build_dir)
            dest.parent.mkdir(parents=True, exist_ok=True)
            self.copy_file(str(stamp), str(dest))

    def get_outputs(self):
        return [*super().get_outputs(), *(str(s) for s, _ in getattr(self, "_stamps", []))]


def _extension(name: str) -> Extension:
    if name in fmu_binary.FMI_VERSIONS_BY_NAME:
        sources = [fmu_binary.FMU_SRC / s for s in fmu_binary.FMU_MODEL_SOURCES]
    else:
        lib = native.LIBRARIES[name]
        sources = [lib.src_dir / s for s in lib.sources]
    return Extension(f"vcs_fmu._native.{name}",
                     sources=[str(s.relative_to(HERE)) for s in sources])


setup(ext_modules=[_extension(name) for name in (*native.LIBRARIES,
                                                 *fmu_binary.FMI_VERSIONS_BY_NAME)],
      cmdclass={"build_ext": BuildNative})
