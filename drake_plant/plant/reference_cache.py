"""A per-process cache of cycle references: the program's inverse kinematics solved once.

The cases of a campaign mostly share their program: solving the inverse kinematics of
every linear move (a damped least-squares solve per 1 ms sample,
:func:`~drake_plant.plant.trajectory.build_reference`) is the costliest step of
building a testbed, and its result depends only on the moves, the home position, the
drives' data, the arm's kinematics, the sample period and the error-message prefix.
:func:`reference` keys on all of them, by value:

- every field of every move (``repr`` of the dataclasses: floats exactly);
- the home position and every array of the :class:`~drake_plant.plant.arm.DriveData`
  (bytes);
- the arm's kinematics as built, not as written in its file (an included file or a
  package counts only through what it builds): for each joint its type, bodies,
  position index, the poses of its two frames and its axis (or a weld's pose), and the
  TCP frame, its pose in its body, the TCP offset and whether the full pose is solved.
  A plant with a joint of any other type than revolute, prismatic or weld is not
  cached;
- ``dt`` and the prefix of error messages.

A hit returns a deep copy (callers may change their reference). A build that raises is
not stored. The cache holds the :data:`MAX_ENTRIES` most recently used references of
the process (a Dask worker keeps it from one case to the next); :func:`clear` empties
it and :func:`enabled` switches it off and on.

Behind it, the testbed's disk cache (``references/`` in
:func:`drake_plant.plant.arm_files.cache_root`, beside the regulator designs) shares
what one process solved with every other: the workers of a campaign, the next ``vcs
simulate`` of the same program. Its files are keyed as the process cache is, and by
the source of the modules that build a reference (a change of the code solves anew);
a file is written whole under a temporary name and renamed into place, so workers
that solve the same reference at once never read half of one, and a file that
cannot be read or written is solved again, never an error.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import os
import pickle
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from drake_plant.plant.trajectory import ArmKinematics, ReferenceTable, build_reference

__all__ = ["MAX_ENTRIES", "clear", "enabled", "key_of", "reference", "stats"]

#: References kept per process (each a few MB at most: N samples x n joints x 4 arrays).
MAX_ENTRIES = 16

_CACHE: OrderedDict[str, ReferenceTable] = OrderedDict()
_STATE = {"enabled": True, "hits": 0, "misses": 0, "disk_hits": 0}
#: The code a reference is solved by: its source is part of a disk entry's name.
_SOURCES = ("trajectory.py", "reference_cache.py")


def _pose_bytes(pose) -> bytes:
    return np.asarray(pose.GetAsMatrix4(), float).tobytes()


def _kinematics_parts(kin: ArmKinematics) -> list | None:
    """What the forward kinematics of ``kin`` depends on; None: not a tree we can key."""
    from pydrake.multibody.tree import JointIndex

    plant = kin.plant
    parts: list = ["kinematics", plant.num_positions(), plant.num_velocities(),
                   plant.num_joints(), plant.num_bodies(), bool(kin.full_pose),
                   np.asarray(kin.offset, float).tobytes()]
    for i in range(plant.num_joints()):
        joint = plant.get_joint(JointIndex(i))
        kind = joint.type_name()
        if kind == "revolute":
            axis = np.asarray(joint.revolute_axis(), float).tobytes()
        elif kind == "prismatic":
            axis = np.asarray(joint.translation_axis(), float).tobytes()
        elif kind == "weld":
            axis = _pose_bytes(joint.X_FM())
        else:
            return None
        parts += [kind, joint.name(), joint.parent_body().name(), joint.child_body().name(),
                  int(joint.parent_body().index()), int(joint.child_body().index()),
                  joint.position_start(), joint.num_positions(), joint.velocity_start(),
                  _pose_bytes(joint.frame_on_parent().GetFixedPoseInBodyFrame()),
                  _pose_bytes(joint.frame_on_child().GetFixedPoseInBodyFrame()), axis]
    frame = kin.frame
    parts += ["tcp", frame.name(), frame.body().name(), int(frame.body().index()),
              _pose_bytes(frame.GetFixedPoseInBodyFrame())]
    return parts


def key_of(moves: Sequence, home_rad: np.ndarray, drives, kin: ArmKinematics, dt: float,
           where: str) -> str | None:
    """The cache key of :func:`~drake_plant.plant.trajectory.build_reference`'s arguments
    (None: not cacheable)."""
    kinematics = _kinematics_parts(kin)
    if kinematics is None:
        return None
    h = hashlib.sha256()
    for part in ([repr(list(moves)), np.asarray(home_rad, float).tobytes(), repr(float(dt)),
                  where]
                 + [f"{f.name}:{np.asarray(getattr(drives, f.name), float).tobytes().hex()}"
                    for f in dataclasses.fields(drives)]
                 + kinematics):
        data = part if isinstance(part, bytes) else repr(part).encode()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def reference(moves: Sequence, home_rad: np.ndarray, drives, kin: ArmKinematics, dt: float,
              where: str) -> ReferenceTable:
    """:func:`~drake_plant.plant.trajectory.build_reference` of the same arguments, from
    the cache when this process built it before."""
    key = key_of(moves, home_rad, drives, kin, dt, where) if _STATE["enabled"] else None
    if key is not None and key in _CACHE:
        _CACHE.move_to_end(key)
        _STATE["hits"] += 1
        return copy.deepcopy(_CACHE[key])
    ref = _read(key) if key is not None else None
    if ref is not None:
        _STATE["disk_hits"] += 1
    else:
        ref = build_reference(moves, home_rad, drives, kin, dt, where)
        if key is not None:
            _STATE["misses"] += 1
            _write(key, ref)
    if key is not None:
        _CACHE[key] = copy.deepcopy(ref)
        while len(_CACHE) > MAX_ENTRIES:
            _CACHE.popitem(last=False)
    return ref


def disk_file(key: str) -> Path:
    """The disk cache's file of a reference of key ``key`` (it may not exist)."""
    from drake_plant.plant.arm_files import cache_root

    code = hashlib.sha256()
    for name in _SOURCES:
        code.update((Path(__file__).parent / name).read_bytes())
    name = hashlib.sha256(f"{key}:{code.hexdigest()}".encode()).hexdigest()[:24]
    return cache_root() / "references" / f"{name}.pickle"


def _read(key: str) -> ReferenceTable | None:
    """The reference stored under ``key``, None if absent or unreadable."""
    try:
        with open(disk_file(key), "rb") as f:
            ref = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError):
        return None
    return ref if isinstance(ref, ReferenceTable) else None


def _write(key: str, ref: ReferenceTable) -> None:
    """Store ``ref`` (floats as their bytes: read back to the bit); a cache that cannot be
    written is skipped."""
    path = disk_file(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            pickle.dump(ref, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError:
        pass


def clear() -> None:
    """Forget every reference this process holds and reset the counts (the disk cache
    stays: remove its folder to empty it)."""
    _CACHE.clear()
    _STATE.update(hits=0, misses=0, disk_hits=0)


def enabled(on: bool | None = None) -> bool:
    """Whether :func:`reference` uses the cache; ``enabled(False)`` switches it off.
    Returns the setting before the call."""
    before = _STATE["enabled"]
    if on is not None:
        _STATE["enabled"] = bool(on)
    return before


def stats() -> dict[str, int]:
    """``hits`` (of this process's cache), ``disk_hits`` (of the disk cache), ``misses``
    (solved here) and ``entries`` of this process's cache."""
    return {"hits": _STATE["hits"], "disk_hits": _STATE["disk_hits"],
            "misses": _STATE["misses"], "entries": len(_CACHE)}
