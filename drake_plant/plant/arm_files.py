"""Arm description files as vendors publish them, made loadable by Drake.

Robot description packages (URDF with ``package://`` meshes, as ROS tools read
them) often hold what Drake refuses or what the testbed must not simulate:

- **packages**: ``package://NAME/...`` URIs resolve through ``[arm] packages``
  (``{ NAME = FOLDER }``; a folder is absolute, relative to the scenario file, or
  ``dist:DISTRIBUTION/PATH``, a folder inside a distribution pip installed, found by
  :mod:`importlib.metadata`, so a scenario runs wherever that package is installed),
  then the ``package.xml`` files found upward from the arm file and
  ``ROS_PACKAGE_PATH``; an unknown package is a one-line error naming it;
- **collision meshes** Drake cannot read (STL, DAE, anything :mod:`trimesh` reads):
  converted once to OBJ in a cache keyed by the mesh's content
  (:func:`mesh_cache_dir`); **visual meshes** Drake cannot show are dropped, with one
  note;
- **a base already welded** to ``world`` by the file: the weld is removed, and the
  scenario's base pose (``[arm] base_xyz_m``) welds that link instead;
- **a material defined twice** (ROS tools take the first): later definitions dropped,
  with a note;
- **joints that are not the arm's** (fingers, grippers): the arm is ``[arm] joints``
  when given, else every revolute joint on the chain from the base to the tool link
  (``[arm] tcp_link``, else the end of the longest revolute chain); every other movable
  joint is made fixed at ``[arm] locked_positions_deg`` of ``[arm] locked_joints``
  (degrees for a revolute joint, metres for a prismatic one), else at 0, and its
  ``<mimic>`` and ``<transmission>`` go with it. An automatic chain leaves out, with a
  note, the joints at its ends that are named as a torso, head, base or wheel (at the
  start) or a gripper, hand or finger (at the end) are (:data:`NOT_ARM_WORDS`);
- **actuators** in any order, or none: Drake makes one actuator per simple
  ``<transmission>``, in the file's order, and none for a transmission it does not
  model (a differential: ``WristTransmission``, ``DifferentialTransmission``). When the
  arm's joints do not each have one in joint order, their transmissions are removed
  (their gear ratio and rotor inertia kept, :attr:`PreparedArm.gear`) and the loader
  creates one actuator per arm joint in joint order, with a note naming them.

A file that needs none of this is parsed as it is; otherwise a prepared copy is
written to the cache (keyed by the file's content and these settings) and parsed
instead. :func:`prepare_arm_file` returns the file to parse and the notes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from drake_plant.packages import ArmFileError, found_packages, resolve_uri

__all__ = ["ArmFileError", "PreparedArm", "mesh_cache_dir", "prepare_arm_file"]

#: Mesh files Drake builds collision geometry from.
COLLISION_EXTENSIONS = (".obj", ".vtk", ".gltf")
#: Mesh files Drake's visualisers show.
VISUAL_EXTENSIONS = (".obj", ".gltf", ".glb")
_MOVABLE = ("revolute", "continuous", "prismatic", "floating", "planar")
#: Words in a joint's name that say it is not the arm's (an automatic chain leaves such
#: joints out at its start and its end): (start, end).
NOT_ARM_WORDS = (("torso", "head", "neck", "base", "wheel", "caster", "waist"),
                 ("gripper", "finger", "hand", "thumb", "palm", "jaw", "grip", "claw"))
_REVOLUTE = ("revolute", "continuous")
#: Bump when the prepared copy's content changes for the same input.
_PREPARE_VERSION = 2


@dataclass
class PreparedArm:
    """What :func:`prepare_arm_file` made of an arm file."""

    #: The file Drake parses: the original, or a prepared copy in the cache.
    path: Path
    #: The original file.
    source: Path
    #: Package name -> folder, for Drake's parser.
    packages: dict[str, Path]
    #: The arm's joints (names, base to tool) and the joints made fixed (name -> value).
    arm_joints: list[str]
    locked: dict[str, float]
    #: Effort limit per arm joint from the file (N m or N), for joints with no actuator.
    effort: dict[str, float]
    #: One line per change made to the file.
    notes: list[str] = field(default_factory=list)
    #: Gear data of transmissions the prepared copy no longer holds: joint name ->
    #: {"gear_ratio": N, "rotor_inertia": J_r} (either may be missing).
    gear: dict[str, dict[str, float]] = field(default_factory=dict)


def cache_root() -> Path:
    """The testbed's cache folder: ``$VCS_CACHE``, else ``vcs-fmu-cache`` in the temporary
    directory."""
    base = os.environ.get("VCS_CACHE")
    return Path(base) if base else Path(tempfile.gettempdir()) / "vcs-fmu-cache"


def mesh_cache_dir() -> Path:
    """Where converted meshes and prepared arm files go: ``cache_root() / "arms"``."""
    return cache_root() / "arms"


def _convert_mesh(src: Path, where: str) -> Path:
    """``src`` as OBJ in the cache (keyed by its content); converted once."""
    data = src.read_bytes()
    digest = hashlib.sha256(data).hexdigest()[:20]
    out = mesh_cache_dir() / "meshes" / f"{digest}.obj"
    if out.is_file():
        return out
    try:
        import trimesh
    except ImportError:                                  # pragma: no cover (a dependency)
        raise ArmFileError(f"{where}: converting {src.name} needs trimesh "
                           f"(pip install trimesh)") from None
    try:
        mesh = trimesh.load(str(src), force="mesh")
    except Exception as exc:                             # noqa: BLE001 (any reader failure)
        raise ArmFileError(f"{where}: cannot read mesh {str(src)!r} for collision geometry "
                           f"({type(exc).__name__}: {exc})") from None
    if mesh.is_empty or len(mesh.faces) == 0:
        raise ArmFileError(f"{where}: mesh {str(src)!r} holds no triangles")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    mesh.export(str(tmp), file_type="obj")
    os.replace(tmp, out)
    return out


def _origin(el: ET.Element | None) -> tuple[list[float], list[float]]:
    if el is None:
        return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    xyz = [float(v) for v in (el.get("xyz") or "0 0 0").split()]
    rpy = [float(v) for v in (el.get("rpy") or "0 0 0").split()]
    return xyz, rpy


def _fix_joint(joint: ET.Element, value: float) -> None:
    """Make ``joint`` fixed at position ``value`` (rad or m): its origin absorbs the motion."""
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    kind = joint.get("type")
    origin = joint.find("origin")
    xyz, rpy = _origin(origin)
    axis_el = joint.find("axis")
    axis = [float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()]
    norm = math.sqrt(sum(a * a for a in axis)) or 1.0
    axis = [a / norm for a in axis]
    X = RigidTransform(RollPitchYaw(rpy), xyz)
    if value != 0.0:
        if kind in _REVOLUTE:
            from pydrake.common.eigen_geometry import AngleAxis

            X = X.multiply(RigidTransform(RotationMatrix(AngleAxis(value, axis)), [0, 0, 0]))
        elif kind == "prismatic":
            X = X.multiply(RigidTransform([value * a for a in axis]))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
        for el in joint.findall(tag):
            joint.remove(el)
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    origin.set("xyz", " ".join(repr(float(v)) for v in X.translation()))
    origin.set("rpy", " ".join(repr(float(v)) for v in RollPitchYaw(X.rotation()).vector()))


def _chain_to(tool: str, parent_joint: dict[str, ET.Element]) -> list[ET.Element]:
    """The joints from the root to link ``tool``, root first."""
    out = []
    link = tool
    seen = set()
    while link in parent_joint and link not in seen:
        seen.add(link)
        j = parent_joint[link]
        out.append(j)
        link = j.find("parent").get("link")
    return out[::-1]


def _not_arm(name: str, end: int) -> bool:
    """A joint named as not the arm's at the chain's start (0) or end (1)."""
    low = name.lower()
    return any(w in low for w in NOT_ARM_WORDS[end])


def _trimmed(chain: list[str]) -> tuple[list[str], list[str]]:
    """The chain without its torso-like start and gripper-like end; (kept, left out)."""
    a, b = 0, len(chain)
    while a < b and _not_arm(chain[a], 0):
        a += 1
    while b > a and _not_arm(chain[b - 1], 1):
        b -= 1
    return chain[a:b], chain[:a] + chain[b:]


def _choose_arm(joints: list[ET.Element], tool: str | None, explicit: list[str] | None,
                where: str, notes: list[str] | None = None) -> list[str]:
    by_name = {j.get("name"): j for j in joints}
    if explicit is not None:
        for name in explicit:
            j = by_name.get(name)
            if j is None:
                raise ArmFileError(f"{where} joints: no joint {name!r} in the arm file "
                                   f"(joints: {', '.join(by_name)})")
            if j.get("type") not in _REVOLUTE + ("prismatic",):
                raise ArmFileError(f"{where} joints: {name!r} is a {j.get('type')} joint, "
                                   f"not a one-dof joint")
        return list(explicit)
    parent_joint = {j.find("child").get("link"): j for j in joints
                    if j.find("child") is not None and j.find("parent") is not None}
    if tool is None:
        best: list[str] = []
        left_out: list[str] = []
        for link in parent_joint:
            chain = [j.get("name") for j in _chain_to(link, parent_joint)
                     if j.get("type") in _REVOLUTE]
            kept, dropped = _trimmed(chain)
            if (len(kept), len(dropped)) > (len(best), len(left_out)):
                best, left_out = kept, dropped
        if left_out and notes is not None:
            notes.append(f"the arm's chain (no [arm] tcp_link): {', '.join(best)}; left out "
                         f"as not the arm's by their names: {', '.join(left_out)} ([arm] "
                         f"tcp_link or joints choose)")
        return best
    if tool not in parent_joint:
        return []
    chain = [j.get("name") for j in _chain_to(tool, parent_joint) if j.get("type") in _REVOLUTE]
    a = 0
    while a < len(chain) - 1 and _not_arm(chain[a], 0):
        a += 1
    if a and notes is not None:
        notes.append(f"the arm's chain to {tool!r}: {', '.join(chain[a:])}; left out as not "
                     f"the arm's by their names: {', '.join(chain[:a])} ([arm] joints "
                     f"chooses)")
    return chain[a:]


def _transmission_joints(tr: ET.Element) -> list[str]:
    """The joints a ``<transmission>`` names (``<joint>``, ``<flexJoint>``, ...)."""
    return [el.get("name") for el in tr if isinstance(el.tag, str)
            and el.tag.lower().endswith("joint") and el.get("name")]


def _transmission_type(tr: ET.Element) -> str:
    return (tr.findtext("type") or tr.get("type") or "").strip()


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1].rsplit(":", 1)[-1]


def _gear_of(tr: ET.Element) -> dict[str, float]:
    """``drake:gear_ratio`` / ``drake:rotor_inertia`` (or ``mechanicalReduction``) of a
    simple transmission."""
    out: dict[str, float] = {}
    for el in tr.iter():
        if not isinstance(el.tag, str):
            continue
        name = _local(el.tag)
        try:
            if name == "gear_ratio" and el.get("value"):
                out["gear_ratio"] = float(el.get("value"))
            elif name == "rotor_inertia" and el.get("value"):
                out["rotor_inertia"] = float(el.get("value"))
        except ValueError:
            continue
    return out


def _arm_transmissions(root: ET.Element, arm: list[str]):
    """Remove the arm's transmissions unless Drake makes one actuator per arm joint from
    them in joint order. Returns (gear data of the removed ones, or None when kept as
    they are; descriptions of transmissions Drake does not model)."""
    simple, ignored, trs = [], [], []
    for tr in root.findall("transmission"):
        names = [n for n in _transmission_joints(tr) if n in arm]
        if not names:
            continue
        trs.append(tr)
        kind = _transmission_type(tr)
        if len(_transmission_joints(tr)) == 1 and (not kind or kind.endswith(
                "SimpleTransmission")):
            simple.append((names[0], tr))
        else:
            ignored.append(f"{tr.get('name') or '?'} ({kind or 'no type'}: "
                           f"{', '.join(names)})")
    declared = [n for n, _ in simple]
    if declared == arm:
        return None, ignored
    if not declared:
        why = "the file declares none"
    elif sorted(declared) == sorted(arm):
        why = f"the file declares them in another order: {', '.join(declared)}"
    else:
        why = f"the file declares them only for {', '.join(declared)}"
    ignored.insert(0, why)
    gear = {n: _gear_of(tr) for n, tr in simple}
    for tr in trs:
        root.remove(tr)
    return {n: g for n, g in gear.items() if g}, ignored


def prepare_arm_file(path: str | Path, packages: dict[str, Path] | None = None, *,
                     joints: list[str] | None = None, locked_joints: list[str] | None = None,
                     locked_positions_deg: list[float] | None = None,
                     tool_link: str | None = None, where: str = "[arm]") -> PreparedArm:
    """Make an arm file loadable by Drake (see the module docstring).

    Parameters
    ----------
    path : path
        The URDF (or SDFormat, parsed as it is: only its packages are resolved).
    packages : dict, optional
        Package name -> folder (:func:`package_folders`); the ``package.xml`` files
        upward from ``path`` and ``ROS_PACKAGE_PATH`` are added after them.
    joints : list of str, optional
        The arm's joints (``[arm] joints``); default: the revolute chain to the tool.
    locked_joints, locked_positions_deg : optional
        Joints made fixed and their positions (degrees; metres for a prismatic joint);
        every movable joint that is not the arm's is locked, at 0 unless given.
    tool_link : str, optional
        The link at the end of the arm's chain (``[arm] tcp_link``).
    where : str
        Prefix of error messages (the scenario file and section).
    """
    path = Path(path).resolve()
    pkgs = dict(packages or {})
    for name, folder in found_packages(path.parent).items():
        pkgs.setdefault(name, folder)
    locked_joints = list(locked_joints or [])
    positions = list(locked_positions_deg or [])
    if positions and len(positions) != len(locked_joints):
        raise ArmFileError(f"{where} locked_positions_deg: {len(positions)} values for "
                           f"{len(locked_joints)} locked_joints")
    if path.suffix.lower() != ".urdf":
        return PreparedArm(path, path, pkgs, joints or [], {}, {})
    try:
        tree = ET.parse(path)
    except ET.ParseError as exc:
        raise ArmFileError(f"{path}: not a readable URDF ({exc})") from None
    root = tree.getroot()
    notes: list[str] = []
    changed = False
    file_where = f"{path.name}"

    # a base welded to world by the file
    for j in list(root.findall("joint")):
        parent = j.find("parent")
        if parent is not None and parent.get("link") == "world":
            child = j.find("child").get("link")
            if j.get("type") != "fixed":
                raise ArmFileError(f"{path}: joint {j.get('name')!r} moves {child!r} relative "
                                   f"to world ({j.get('type')}); an arm's base must be fixed")
            root.remove(j)
            notes.append(f"the file welds {child!r} to world (joint {j.get('name')!r}): the "
                         f"scenario's [arm] base_xyz_m places it instead")
            changed = True
    for link in list(root.findall("link")):
        if link.get("name") == "world":
            root.remove(link)
            changed = True

    # materials defined twice
    seen_materials: set[str] = set()
    dropped = []
    for m in list(root.findall("material")):
        name = m.get("name")
        if name in seen_materials:
            root.remove(m)
            dropped.append(name)
            changed = True
        seen_materials.add(name)
    if dropped:
        notes.append(f"material defined more than once, the first kept: "
                     f"{', '.join(sorted(set(dropped)))}")

    # joints: the arm's, and the locked rest
    all_joints = root.findall("joint")
    arm = _choose_arm(all_joints, tool_link, joints, where, notes)
    if not arm:
        raise ArmFileError(f"{path}: no revolute joint chain "
                           + (f"to the tool link {tool_link!r}" if tool_link else "found")
                           + f"; name the arm's joints in {where} joints")
    by_name = {j.get("name"): j for j in all_joints}
    for name in locked_joints:
        if name not in by_name:
            raise ArmFileError(f"{where} locked_joints: no joint {name!r} in {path.name}")
        if name in arm:
            raise ArmFileError(f"{where} locked_joints: {name!r} is one of the arm's joints")
    lock: dict[str, float] = {}
    for j in all_joints:
        name = j.get("name")
        if j.get("type") in _MOVABLE and name not in arm:
            if name in locked_joints and positions:
                v = float(positions[locked_joints.index(name)])
                lock[name] = math.radians(v) if j.get("type") in _REVOLUTE else v
            else:
                lock[name] = 0.0
    auto = [n for n in lock if n not in locked_joints]
    for name, value in lock.items():
        _fix_joint(by_name[name], value)
        changed = True
    if lock:
        notes.append("joints held fixed (not the arm's): " + ", ".join(lock)
                     + (f" ({', '.join(auto)} at 0: not on the arm's chain; [arm] "
                        f"locked_joints and locked_positions_deg choose)" if auto else ""))
    for j in all_joints:
        mimic = j.find("mimic")
        if mimic is not None and mimic.get("joint") in lock:
            j.remove(mimic)
    for tr in list(root.findall("transmission")):
        names = {el.get("name") for el in tr.findall("joint")}
        if names & set(lock):
            root.remove(tr)

    # actuators: one per arm joint, in joint order
    gear, ignored = _arm_transmissions(root, arm)
    if gear is not None:
        changed = True
        notes.append(f"actuators made in joint order for {', '.join(arm)} ({ignored.pop(0)})")
    else:
        gear = {}
    if ignored:
        notes.append("transmissions Drake does not model, left out: " + "; ".join(ignored)
                     + ": each of their joints gets an actuator of its own ([drives] "
                       "gear_ratio and rotor_inertia_kg_m2 give its gear data)")

    # ROS-only joint elements Drake warns about and ignores
    for j in root.findall("joint"):
        for tag in ("safety_controller", "calibration"):
            for el in j.findall(tag):
                j.remove(el)
                changed = True

    # meshes
    visual_dropped = 0
    converted = 0
    for link in root.findall("link"):
        for tag in ("collision", "visual"):
            for g in list(link.findall(tag)):
                mesh = g.find("geometry/mesh")
                if mesh is None or not mesh.get("filename"):
                    continue
                uri = mesh.get("filename")
                src = resolve_uri(uri, path.parent, pkgs,
                                  f"{file_where} link {link.get('name')!r}")
                ext = src.suffix.lower()
                if tag == "visual":
                    if ext not in VISUAL_EXTENSIONS:
                        link.remove(g)
                        visual_dropped += 1
                        changed = True
                    elif not uri.startswith("package://") and not Path(uri).is_absolute():
                        mesh.set("filename", str(src))
                        changed = True
                    continue
                if not src.is_file():
                    raise ArmFileError(f"{file_where} link {link.get('name')!r}: collision "
                                       f"mesh {uri!r} not found ({src})")
                if ext in COLLISION_EXTENSIONS:
                    if not uri.startswith("package://") and not Path(uri).is_absolute():
                        mesh.set("filename", str(src.resolve()))
                        changed = True
                    continue
                mesh.set("filename", str(_convert_mesh(src, file_where)))
                converted += 1
                changed = True
    if converted:
        notes.append(f"{converted} collision meshes converted to OBJ (cached in "
                     f"{mesh_cache_dir() / 'meshes'})")
    if visual_dropped:
        notes.append(f"{visual_dropped} visual meshes Drake cannot show (not "
                     f"{'/'.join(e[1:] for e in VISUAL_EXTENSIONS)}) left out")

    effort = {}
    for name in arm:
        lim = by_name[name].find("limit")
        e = float(lim.get("effort")) if lim is not None and lim.get("effort") else math.inf
        effort[name] = e if e > 0 else math.inf
    if not changed:
        return PreparedArm(path, path, pkgs, arm, lock, effort, notes, gear)
    # the file's folder is part of the key: relative mesh paths become absolute ones
    key = json.dumps({"v": _PREPARE_VERSION, "source": str(path),
                      "file": hashlib.sha256(path.read_bytes()).hexdigest(),
                      "packages": {k: str(v) for k, v in sorted(pkgs.items())},
                      "arm": arm, "lock": lock}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:20]
    out = mesh_cache_dir() / "prepared" / digest / path.name
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, out)
    return PreparedArm(out, path, pkgs, arm, lock, effort, notes, gear)
