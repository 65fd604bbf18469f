"""Build the sensor FMU: describe, pack the prebuilt binary and the sources, validate.

:func:`build_fmu` does the whole job in one call::

    from fmu_build.build import build_fmu
    build_fmu("VirtualCollisionSensor.fmu", n_joints=6, fmi_version="3")

1. the variables are derived from :class:`vcs_fmu.SensorParams`
   (:mod:`fmu_build.variables`);
2. ``modelDescription.xml`` and the variable table the binary reads at
   instantiation (``resources/vcs_variables.txt``) are written from them, with
   the C sources (the core from ``vcs_fmu/csrc``, the model and FMI wrappers
   from ``fmu_build/csrc``) and, for FMI 3, ``sources/buildDescription.xml``;
3. the binary built with the package for this FMI version
   (:func:`fmu_build.native_binary.fmu_binary_path`; the same for any number of joints)
   goes into ``binaries/<platform>/``: no compiler needed. With ``compile=True``
   (``vcs build-fmu --compile``) the staged sources are compiled instead, with
   the machine's C compiler against the FMI headers that ship with fmpy;
4. everything is packed into the ``.fmu`` (so ``fmpy compile`` can rebuild
   it), and ``fmpy.validation.validate_fmu`` checks the result.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

from fmu_build import model_description as md
from fmu_build.documentation import documentation_html
from fmu_build.native_binary import (
    FMI_HEADERS,
    fmu_binary_path,
    fmu_compile_command,
    stage_fmu_sources,
)
from fmu_build.variables import build_variables, check_units_cover_params
from vcs_fmu.native import (
    CORE,
    cache_dir,
    compile_to,
    find_c_compiler,
    require_c_compiler,
    shared_library_suffix,
)
from vcs_fmu.outputs import OutputError, check_output_file
from vcs_fmu.params import SensorParams

__all__ = [
    "DEFAULT_BUFFER_CAPACITY",
    "DEFAULT_FMI_VERSION",
    "DEFAULT_JOINTS",
    "BuildError",
    "build_fmu",
    "cli_build_fmu",
    "compile_binary",
    "copy_binary",
    "find_c_compiler",
    "fmi_headers_dir",
    "joints_and_params",
    "pack",
    "platform_dir",
    "sensor_fmu_path",
    "stage_sources",
    "validate",
]

HERE = Path(__file__).resolve().parent
#: Joints of ``vcs build-fmu`` when neither --joints nor --params says.
DEFAULT_JOINTS = 6
#: FMI version of ``vcs build-fmu`` without --fmi-version.
DEFAULT_FMI_VERSION = "2"
#: Capacity of the unsteady-state buffers of a built FMU (largest us_buffer_len).
DEFAULT_BUFFER_CAPACITY = 20_000
#: Bins of the cycle envelope a built FMU can hold (largest envelope_bins):
#: the default envelope_bins, 32 bytes per bin and joint plus 8 per bin.
DEFAULT_ENVELOPE_CAPACITY = SensorParams().envelope_bins


class BuildError(RuntimeError):
    """The compiler failed or the built FMU did not validate."""


def fmi_headers_dir() -> Path:
    """The FMI 2 and FMI 3 headers the FMU is compiled against."""
    return FMI_HEADERS


def platform_dir(fmi_version: str) -> str:
    """Folder under ``binaries/``: FMI 2 ``linux64``, FMI 3 ``x86_64-linux`` (and so on)."""
    import fmpy

    return fmpy.platform if fmi_version == "2" else fmpy.platform_tuple


def stage_sources(stage: Path, n_joints: int, fmi_version: str,
                  params: SensorParams | None = None,
                  buffer_capacity: int = DEFAULT_BUFFER_CAPACITY,
                  integer_enum_copies: bool = False,
                  envelope_capacity: int = DEFAULT_ENVELOPE_CAPACITY) -> tuple[str, float]:
    """Write the unpacked FMU (XML and sources, no binary) into ``stage``.

    Returns the instantiation token and the default step size (dt).
    """
    check_units_cover_params()
    params = params if params is not None else SensorParams(n_joints=n_joints)
    if params.us_buffer_len > buffer_capacity:
        raise ValueError(f"us_buffer_len: {params.us_buffer_len} exceeds the buffer capacity "
                         f"{buffer_capacity} of the FMU")
    if params.envelope_bins > envelope_capacity:
        raise ValueError(f"envelope_bins: {params.envelope_bins} exceeds the envelope capacity "
                         f"{envelope_capacity} of the FMU")
    variables = build_variables(n_joints, fmi_version, params, integer_enum_copies)
    sources = stage / "sources"
    blob = b""
    for name in stage_fmu_sources(sources, fmi_version):
        blob += (sources / name).read_bytes()
    blob += str(buffer_capacity).encode()
    blob += b"/" + str(envelope_capacity).encode()
    body = md.variables_table_body(variables, n_joints, buffer_capacity, envelope_capacity)
    token = md.instantiation_token(fmi_version, variables, blob, body)
    resources = stage / "resources"
    resources.mkdir(exist_ok=True)
    (resources / "vcs_variables.txt").write_text(md.variables_table(token, body),
                                                  encoding="utf-8", newline="\n")
    if fmi_version == "2":
        xml = md.model_description_fmi2(variables, token, params.dt)
    else:
        xml = md.model_description_fmi3(variables, token, params.dt)
        (sources / "buildDescription.xml").write_bytes(md.build_description_fmi3())
    (stage / "modelDescription.xml").write_bytes(xml)
    doc = stage / "documentation"
    doc.mkdir(exist_ok=True)
    (doc / "index.html").write_text(
        documentation_html(variables, n_joints, fmi_version, params.dt, md.DESCRIPTION,
                           integer_enum_copies), encoding="utf-8")
    return token, params.dt


def compile_binary(stage: Path, fmi_version: str, cc: str | None = None,
                   extra_flags: tuple[str, ...] = ()) -> Path:
    """Compile ``stage/sources`` into ``stage/binaries/<platform>/<id><suffix>``."""
    cc = require_c_compiler("the FMU from its sources", cc)
    out_dir = stage / "binaries" / platform_dir(fmi_version)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / (md.MODEL_IDENTIFIER + shared_library_suffix())
    compile_to(lambda part: fmu_compile_command(stage / "sources", cc, part, extra_flags), lib,
               "the FMU")
    return lib


def copy_binary(stage: Path, fmi_version: str) -> Path:
    """Put the prebuilt binary (:func:`fmu_build.native_binary.fmu_binary_path`) into
    ``stage/binaries/<platform>/``."""
    prebuilt = fmu_binary_path(fmi_version)
    out_dir = stage / "binaries" / platform_dir(fmi_version)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / prebuilt.name
    shutil.copyfile(prebuilt, lib)
    return lib


def pack(stage: Path, out: Path) -> Path:
    """Zip the staged folder into ``out``."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(stage.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(stage).as_posix())
    tmp.replace(out)
    return out


def validate(path: str | Path) -> list[str]:
    """Problems ``fmpy.validation.validate_fmu`` finds (empty list: none)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


def build_fmu(out: str | Path = "VirtualCollisionSensor.fmu", n_joints: int = 6,
              fmi_version: str = DEFAULT_FMI_VERSION, params: SensorParams | None = None,
              buffer_capacity: int = DEFAULT_BUFFER_CAPACITY, cc: str | None = None,
              check: bool = True, integer_enum_copies: bool = False,
              envelope_capacity: int = DEFAULT_ENVELOPE_CAPACITY,
              compile: bool = False) -> Path:
    """Build the co-simulation FMU of the sensor.

    Parameters
    ----------
    out : path
        The ``.fmu`` file to write.
    n_joints : int
        Joints the FMU is built for (its arrays and scalar families have n entries).
    fmi_version : {"2", "3"}
    params : SensorParams, optional
        Start values of the parameters (default ``SensorParams(n_joints=n_joints)``).
    buffer_capacity : int
        Largest ``us_buffer_len`` the FMU accepts (memory is allocated once, at
        instantiation: 16 bytes per joint and sample of capacity).
    cc : str, optional
        C compiler command with ``compile`` (default ``$CC``, cc, gcc or clang).
    check : bool
        Run fmpy's validation and raise :class:`BuildError` on any problem.
    integer_enum_copies : bool
        Add an Integer output beside each enumeration output (``joint_state_code``,
        ``adapt_state_code``) for importers that drop enumerations (libcosim, ecos).
    envelope_capacity : int
        Largest ``envelope_bins`` the FMU accepts with ``cycle_envelope`` on
        (allocated at instantiation: 32 bytes per bin and joint plus 8 bytes
        per bin; 1.6 MB for 6 joints and the default 8192).
    compile : bool
        Compile the binary from the FMU's sources with the machine's C compiler,
        instead of packing the binary built with the package (the same for every
        number of joints, read from :func:`fmu_build.native_binary.fmu_binary_path`).

    Returns
    -------
    Path of the written FMU.

    Raises
    ------
    ValueError
        Bad arguments, or ``compile`` and no C compiler on the machine.
    vcs_fmu.native.NativeLibraryError
        The package's binary for this FMI version is missing or stale.
    OutputError
        ``out`` cannot be written (checked before building; a file is renamed into place
        only when complete and valid, so a failure leaves nothing behind).
    BuildError
        Compilation or validation failed.
    """
    fmi_version = str(fmi_version)
    if fmi_version not in ("2", "3"):
        raise ValueError(f"fmi_version: must be 2 or 3, got {fmi_version!r}")
    if isinstance(n_joints, bool) or not isinstance(n_joints, int) or not 1 <= n_joints <= 1000:
        raise ValueError(f"joints: must be an integer from 1 to 1000, got {n_joints!r}")
    if params is not None and params.n_joints != n_joints:
        raise ValueError(f"params: built for {params.n_joints} joints, the FMU for {n_joints}")
    if not 1 <= buffer_capacity <= 1_000_000:
        raise ValueError("buffer_capacity: must be 1 to 1e6 samples")
    if not 0 <= envelope_capacity <= 1_000_000:
        raise ValueError("envelope_capacity: must be 0 to 1e6 bins")
    out = Path(out)
    if out.suffix.lower() != ".fmu":
        raise ValueError(f"out: an FMU file name ends in .fmu, got {str(out)!r}")
    if compile:
        cc = require_c_compiler("the FMU from its sources", cc)
    check_output_file(out)
    with tempfile.TemporaryDirectory(prefix="vcs-fmu-") as tmp:
        stage = Path(tmp) / "fmu"
        stage.mkdir()
        stage_sources(stage, n_joints, fmi_version, params, buffer_capacity,
                      integer_enum_copies, envelope_capacity)
        if compile:
            compile_binary(stage, fmi_version, cc)
        else:
            copy_binary(stage, fmi_version)
        packed = pack(stage, Path(tmp) / out.name)
        if check:
            problems = validate(packed)
            if problems:
                raise BuildError(f"{out}: fmpy validation found {len(problems)} problem(s):\n"
                                 + "\n".join(problems))
        _move_into_place(packed, out)
    return out


def _move_into_place(built: Path, out: Path) -> None:
    """Rename the finished FMU to ``out`` (via a hidden sibling, so ``out`` is never partial)."""
    tmp = out.with_name(f".{out.name}.{os.getpid()}.partial")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built, tmp)
        os.replace(tmp, out)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OutputError(f"{out}: cannot write it ({exc.strerror})") from None
        raise


def sensor_fmu_path(n_joints: int, fmi_version: str = "2") -> Path:
    """The sensor FMU for n joints, built once into a cache folder (not the repository).

    The folder is keyed by a hash of everything the FMU is made from: the C
    sources, this package, and the parameters and signals of ``vcs_fmu``.
    """
    digest = hashlib.sha256()
    core = CORE.src_dir
    files = (sorted(core.glob("*.[ch]")) + sorted(HERE.rglob("*.[chp]*"))
             + [core.parent / "params.py", core.parent / "signals.py"])
    for p in files:
        if p.is_file() and p.suffix in (".c", ".h", ".py"):
            digest.update(p.read_bytes())
    folder = cache_dir() / "fmu" / digest.hexdigest()[:16]
    path = folder / f"VirtualCollisionSensor_fmi{fmi_version}_{n_joints}j.fmu"
    if not path.exists():
        folder.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=folder)) / path.name
        build_fmu(tmp, n_joints=n_joints, fmi_version=fmi_version)
        os.replace(tmp, path)
        shutil.rmtree(tmp.parent, ignore_errors=True)
    return path


def joints_and_params(joints: int | None, params_file: str | None,
                      ) -> tuple[int, SensorParams | None]:
    """The joints of ``vcs build-fmu`` and its start values from ``--joints`` and ``--params``.

    A parameter file that sets ``n_joints`` decides the joints when ``--joints`` is not
    given; given both, they must agree (``ValueError`` naming the file and key otherwise).
    Without either, :data:`DEFAULT_JOINTS`.
    """
    if not params_file:
        return (DEFAULT_JOINTS if joints is None else joints), None
    in_file = SensorParams.read_toml_dict(params_file).get("n_joints")
    if joints is not None and in_file is not None and in_file != joints:
        raise ValueError(f"{params_file}: n_joints = {in_file!r}, but --joints {joints}: "
                         f"give one of them, or the same number")
    n = joints if joints is not None else in_file if in_file is not None else DEFAULT_JOINTS
    return n, SensorParams.from_toml(params_file, n_joints=n)


def cli_build_fmu(args) -> int:
    """``vcs build-fmu``: args.joints (None: from --params or 6), args.fmi_version ("2" or
    "3"), args.out, args.params, args.integer_enum_copies, args.compile."""
    n, params = joints_and_params(args.joints, getattr(args, "params", None))
    version = str(args.fmi_version)
    out = Path(args.out) if args.out else Path("VirtualCollisionSensor.fmu")
    copies = bool(getattr(args, "integer_enum_copies", False))
    try:
        path = build_fmu(out, n_joints=n, fmi_version=version, params=params,
                         integer_enum_copies=copies,
                         compile=bool(getattr(args, "compile", False)))
    except BuildError as exc:
        print(f"vcs build-fmu: error: {exc}", file=sys.stderr)
        return 1
    extra = ", Integer copies of the enumeration outputs" if copies else ""
    joints = "1 joint" if n == 1 else f"{n} joints"
    print(f"{path}: FMI {version}.0 co-simulation FMU, {joints}{extra}, "
          f"binary for {platform_dir(version)}, sources included; fmpy validation: no problems")
    return 0
