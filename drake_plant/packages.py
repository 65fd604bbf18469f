"""ROS-style packages: where ``package://NAME/...`` points.

A package's folder comes from ``[arm] packages`` (``{ NAME = FOLDER }``: absolute,
relative to the scenario file, or ``dist:DISTRIBUTION/PATH``, a folder inside a
distribution pip installed, found by :mod:`importlib.metadata`), then from the
``package.xml`` files upward from the arm file, then ``ROS_PACKAGE_PATH``.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["ArmFileError", "found_packages", "package_folders", "resolve_uri"]


class ArmFileError(ValueError):
    """An arm file that cannot be loaded: the message names the file and what to give."""


def _dist_folder(spec: str, where: str) -> Path:
    from importlib import metadata

    name, _, sub = spec.partition("/")
    try:
        dist = metadata.distribution(name)
    except metadata.PackageNotFoundError:
        raise ArmFileError(f"{where}: {('dist:' + spec)!r}: no installed distribution {name!r} "
                           f"(pip install {name})") from None
    return Path(str(dist.locate_file(sub or ".")))


def package_folders(given: dict | None, scenario_path: Path | None = None,
                    where: str = "[arm] packages") -> dict[str, Path]:
    """``[arm] packages`` as name -> existing folder.

    A folder is absolute, relative to ``scenario_path``'s folder, or
    ``dist:DISTRIBUTION/PATH`` (a folder inside an installed distribution).
    """
    out: dict[str, Path] = {}
    for name, folder in (given or {}).items():
        if not isinstance(name, str) or not name or not isinstance(folder, str) or not folder:
            raise ArmFileError(f"{where}: must map package names to folders, got "
                               f"{name!r} = {folder!r}")
        if folder.startswith("dist:"):
            path = _dist_folder(folder[5:], f"{where} {name}")
        else:
            path = Path(folder).expanduser()
            if not path.is_absolute() and scenario_path is not None:
                path = Path(scenario_path).parent / path
        if not path.is_dir():
            raise ArmFileError(f"{where} {name}: folder {str(path)!r} not found")
        out[name] = path.resolve()
    return out


def found_packages(start: Path) -> dict[str, Path]:
    """Packages named by ``package.xml`` files upward from ``start`` and on
    ``ROS_PACKAGE_PATH`` (nearest first)."""
    out: dict[str, Path] = {}

    def add(folder: Path) -> None:
        xml = folder / "package.xml"
        if xml.is_file():
            try:
                name = ET.parse(xml).getroot().findtext("name")
            except ET.ParseError:
                return
            if name and name.strip() not in out:
                out[name.strip()] = folder.resolve()

    for folder in [start, *start.parents]:
        add(folder)
    for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if entry and Path(entry).is_dir():
            add(Path(entry))
            for sub in sorted(Path(entry).iterdir()):
                if sub.is_dir():
                    add(sub)
    return out


def resolve_uri(uri: str, base_dir: Path, packages: dict[str, Path], where: str) -> Path:
    """A file named as URDF names it (``package://``, ``file://``, relative or absolute)."""
    if uri.startswith("package://"):
        name, _, rest = uri[len("package://"):].partition("/")
        if name not in packages:
            raise ArmFileError(
                f"{where}: package {name!r} (in {uri!r}) is not known: give its folder in the "
                f"scenario, [arm] packages = {{ \"{name}\" = \"FOLDER\" }} (or "
                f"\"dist:DISTRIBUTION/PATH\" for a pip-installed one), or on ROS_PACKAGE_PATH")
        return packages[name] / rest
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    p = Path(uri)
    return p if p.is_absolute() else base_dir / p
