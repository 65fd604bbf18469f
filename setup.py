"""Build backend hook: compile the package's native libraries (``vcs_fmu/native.py``).

The libraries are plain shared libraries loaded with ctypes, not Python extension
modules; they are declared as extensions so setuptools builds a platform wheel and
``pip install -e .`` builds them in place. The compile commands and flags are those
of ``vcs_fmu/native.py`` (loaded by path: the package's dependencies are not
installed at build time).
"""

import importlib.util
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("_vcs_native", HERE / "vcs_fmu" / "native.py")
native = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(native)


class BuildNative(build_ext):
    """Compile each library with :func:`vcs_fmu.native.build_library`."""

    def get_ext_filename(self, fullname):
        package, _, name = fullname.rpartition(".")
        lib = native.LIBRARIES[name]
        return str(Path(*package.split("."), lib.file_name))

    def build_extension(self, ext):
        name = ext.name.rpartition(".")[2]
        out = Path(self.get_ext_fullpath(ext.name))
        native.build_library(name, out)
        # the source hash beside the library, installed with it
        self._stamps = getattr(self, "_stamps", []) + [out.parent / f"{name}.sha256"]

    def copy_extensions_to_source(self):
        super().copy_extensions_to_source()
        build_py = self.get_finalized_command("build_py")
        for stamp in getattr(self, "_stamps", []):
            dest = Path(build_py.get_package_dir("vcs_fmu._native")) / stamp.name
            if stamp.resolve() != dest.resolve():
                self.copy_file(str(stamp), str(dest))

    def get_outputs(self):
        return [*super().get_outputs(), *(str(s) for s in getattr(self, "_stamps", []))]


def _extension(name: str) -> Extension:
    lib = native.LIBRARIES[name]
    return Extension(f"vcs_fmu._native.{name}",
                     sources=[str((lib.src_dir / s).relative_to(HERE)) for s in lib.sources])


setup(ext_modules=[_extension(name) for name in native.LIBRARIES],
      cmdclass={"build_ext": BuildNative})
