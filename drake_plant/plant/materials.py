"""The material table of the obstacles (``drake_plant/plant/data/materials.toml``).

Each material carries Drake's hydroelastic modulus, the Hunt-Crossley
dissipation, friction against the arm's steel and a point-contact stiffness,
each with its source in the data file.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ALIASES", "DATA_FILE", "Material", "arm_friction", "geometry_friction", "get_material",
           "load_materials"]

DATA_FILE = Path(__file__).resolve().parent / "data" / "materials.toml"

#: Accepted spellings of the paper's three materials and the other two.
ALIASES = {"cardboard": "paper_cardboard", "paper": "paper_cardboard",
           "styrofoam": "polystyrene", "eps": "polystyrene", "foam": "foam_rubber"}


@dataclass(frozen=True)
class Material:
    """One material (units in the names)."""

    name: str
    hydroelastic_modulus_pa: float
    hunt_crossley_dissipation_s_m: float
    friction_static: float
    friction_dynamic: float
    point_stiffness_n_m: float
    color: tuple[float, float, float, float]
    source: str


def load_materials(path: Path = DATA_FILE) -> dict[str, Material]:
    """All materials of the table, by name (the arm's own entry excluded)."""
    data = tomllib.loads(path.read_text())
    out = {}
    for name, d in data.items():
        if name == "steel_arm":
            continue
        out[name] = Material(name=name, color=tuple(d["color"]),
                             **{k: v for k, v in d.items() if k != "color"})
    return out


def arm_friction(path: Path = DATA_FILE) -> tuple[float, float]:
    """Static and dynamic friction of the arm's surface (steel)."""
    d = tomllib.loads(path.read_text())["steel_arm"]
    return d["friction_static"], d["friction_dynamic"]


def get_material(name: str, where: str = "") -> Material:
    """A material by name or alias; ``ValueError`` naming ``where`` if unknown."""
    table = load_materials()
    key = ALIASES.get(name, name)
    if key not in table:
        raise ValueError(f"{where} material: unknown material {name!r} "
                         f"(known: {', '.join(sorted(table))})")
    return table[key]


def geometry_friction(pair_mu: float, arm_mu: float) -> float:
    """Per-geometry coefficient that Drake's rule combines with the arm's to ``pair_mu``.

    Drake combines mu = 2 mu1 mu2 / (mu1 + mu2); solving for mu2 gives
    mu2 = pair_mu mu_arm / (2 mu_arm - pair_mu), valid for pair_mu < 2 mu_arm
    (else the largest usable value is returned).
    """
    if pair_mu >= 2 * arm_mu * 0.999:
        return 100.0
    return pair_mu * arm_mu / (2 * arm_mu - pair_mu)
