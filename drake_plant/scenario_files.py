"""Reading scenario files: TOML, ``extends`` and the merge of one file over another.

The first of the two steps of loading a scenario (:func:`load_raw`: the merged dict and
where each key came from); :mod:`drake_plant.scenario` types and validates the result.
Imports nothing of ours.
"""

from __future__ import annotations

import copy
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ALTERNATIVES", "FILE_KEYS", "MERGED_BY_NAME", "RawScenario", "ScenarioError",
           "entry_name", "load_raw", "merge"]

#: Arrays of tables merged entry by entry (matched by ``name``) under ``extends``.
MERGED_BY_NAME = ("obstacles",)
#: Keys that are alternatives, per table: under ``extends`` a file that sets one of a
#: group drops the others set by the file it extends.
ALTERNATIVES: dict[tuple, tuple[tuple[str, ...], ...]] = {
    ("run",): (("cycles", "duration_s"), ("adapt_request_s", "adapt_request_cycle")),
}
#: Top-level keys that are no section: the file a scenario extends, and the JSON Schema
#: an editor checks it against (``"$schema" = "..."``, as taplo reads it).
FILE_KEYS = ("extends", "$schema")


class ScenarioError(ValueError):
    """A scenario file is invalid; the message names the file and the key."""


@dataclass
class RawScenario:
    """The merged TOML of a scenario before typing, and where each key came from.

    ``origin`` maps a key's address (``("drives", "seed")``,
    ``("obstacles", "cardboard_box", "mass_kg")``) to the file that set it;
    an error about a key names that file.
    """

    path: Path
    data: dict[str, Any]
    origin: dict[tuple, Path] = field(default_factory=dict)

    def file_of(self, *address: Any) -> Path:
        """The file that set ``address`` or the nearest table above it (else :attr:`path`)."""
        for k in range(len(address), 0, -1):
            if address[:k] in self.origin:
                return self.origin[address[:k]]
        return self.path


def _read_toml(path: Path) -> dict[str, Any]:
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, expected a scenario file (TOML)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scenario file not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def entry_name(entry: Any) -> str | None:
    """The ``name`` of an array-of-tables entry merged by name (None: not one)."""
    name = entry.get("name") if isinstance(entry, dict) else None
    return name if isinstance(name, str) else None


def _origins(data: dict[str, Any], path: Path, address: tuple = ()) -> dict[tuple, Path]:
    """Every key address of one file's TOML, all set by ``path``."""
    out = {}
    for key, value in data.items():
        here = address + (key,)
        out[here] = path
        if isinstance(value, dict):
            out.update(_origins(value, path, here))
        elif not address and key in MERGED_BY_NAME and isinstance(value, list):
            for entry in value:
                if entry_name(entry) is not None:
                    out.update(_origins(entry, path, here + (entry_name(entry),)))
    return out


def merge(base: dict[str, Any], over: dict[str, Any], _at: tuple = ()) -> dict[str, Any]:
    """``base`` with ``over`` on top (``extends``): a new dict, neither argument changed.

    - Tables merge key by key, recursively.
    - The arrays of tables in :data:`MERGED_BY_NAME` (``[[obstacles]]``)
      merge entry by entry, matched by ``name``; new names are appended in
      their order; an empty array (``obstacles = []``) removes them all.
    - Keys that are alternatives (:data:`ALTERNATIVES`: ``[run] cycles`` or
      ``duration_s``, ``adapt_request_s`` or ``adapt_request_cycle``): setting
      one drops the others ``base`` set.
    - Every other value, arrays included (``[[program.moves]]``), is replaced.
    """
    out = copy.deepcopy(base)
    for group in ALTERNATIVES.get(_at, ()):
        if any(key in over for key in group):
            for key in group:
                out.pop(key, None)
    for key, value in over.items():
        old = out.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            out[key] = merge(old, value, _at + (key,))
        elif not _at and key in MERGED_BY_NAME and isinstance(old, list) \
                and isinstance(value, list) and value:
            by_name = {entry_name(e): i for i, e in enumerate(old) if entry_name(e) is not None}
            for entry in value:
                i = by_name.get(entry_name(entry))
                if i is None:
                    out[key].append(copy.deepcopy(entry))
                else:
                    out[key][i] = merge(old[i], entry, (key, entry_name(entry)))
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_raw(path: str | Path, _chain: tuple[Path, ...] = ()) -> RawScenario:
    """Read a scenario file and the files it ``extends``, merged (not yet typed).

    Raises
    ------
    FileNotFoundError
        The file or a file it extends does not exist.
    ValueError
        (:class:`ScenarioError`) Not valid TOML (naming the file); ``extends``
        not a string, or a cycle of ``extends``.
    """
    path = Path(path)
    data = _read_toml(path)
    origin = _origins(data, path)
    parent = data.pop("extends", None)
    origin.pop(("extends",), None)
    data.pop("$schema", None)
    origin.pop(("$schema",), None)
    if parent is None:
        return RawScenario(path, data, origin)
    if not isinstance(parent, str):
        raise ScenarioError(f"{path}: extends: must be a file name (a string), got {parent!r}")
    target = Path(os.path.normpath(path.parent / parent))
    chain = _chain + (path.resolve(),)
    if target.resolve() in chain:
        names = " -> ".join(str(p) for p in chain + (target.resolve(),))
        raise ScenarioError(f"{path}: extends: a cycle of extends ({names})")
    if target.is_dir():
        raise ScenarioError(f"{path}: extends: {str(target)!r} is a directory, expected a "
                            f"scenario file")
    if not target.is_file():
        raise FileNotFoundError(f"{path}: extends: scenario file {str(target)!r} not found")
    base = load_raw(target, chain)
    return RawScenario(path, merge(base.data, data), {**base.origin, **origin})
