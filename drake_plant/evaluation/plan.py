"""The evaluation plan: ``evaluation.toml`` of a folder of scenarios.

The plan names which scenarios are the paper's Table 1/2 tests and Table 3/4
tests (with the paper's values), the false-alarm soak, the workpiece left in
the gripper, the stuck electrode, the observer's settings and the
approach-speed sweep, and the gearbox study (the same hit with rigid joints and
elastic gearboxes of scaled stiffness). Without it every scenario in the folder is a collision
test.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

__all__ = ["PLAN_FILE", "load_plan"]

PLAN_FILE = "evaluation.toml"
#: Keys allowed in the plan, per section.
_PLAN_KEYS = {
    "evaluation": {"title", "speed_scales"},
    "table1": {"file", "label", "paper_dt_adapt_s", "paper_dt_basic_s", "paper_reduction_pct"},
    "table3": {"file", "label", "paper_dt_adapt_s", "paper_axes_adapt"},
    "soak": {"file", "duration_s"},
    "payload_left": {"file", "cycle", "segment", "added_kg"},
    "electrode": {"file", "cycle", "segment", "stiffness_n_m", "damping_n_s_m", "break_force_n"},
    "observer": {"gain_1_s", "margin"},
    "gearbox": {"file", "stiffness_from", "scales"},
}


def load_plan(folder: Path) -> dict[str, Any]:
    """Read ``folder/evaluation.toml`` (or make a plan from the scenario files).

    Raises
    ------
    ValueError
        The folder does not exist or holds no scenario; an unknown key; a
        scenario named in the plan is missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of scenario files")
    files = sorted(p.name for p in folder.glob("*.toml") if p.name != PLAN_FILE)
    if not files:
        raise ValueError(f"{folder}: no scenario files (*.toml)")
    plan: dict[str, Any] = {"evaluation": {}, "table1": [], "table3": [], "soak": None,
                            "payload_left": None, "electrode": None, "observer": {},
                            "gearbox": None}
    pf = folder / PLAN_FILE
    if pf.is_file():
        try:
            data = tomllib.loads(pf.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{pf}: not valid TOML: {exc}") from None
        for section, value in data.items():
            if section not in _PLAN_KEYS:
                raise ValueError(f"{pf}: [{section}]: unknown section "
                                 f"(known: {', '.join(sorted(_PLAN_KEYS))})")
            items = value if isinstance(value, list) else [value]
            for item in items:
                bad = sorted(set(item) - _PLAN_KEYS[section])
                if bad:
                    raise ValueError(f"{pf}: [{section}] {bad[0]}: unknown key "
                                     f"(known: {', '.join(sorted(_PLAN_KEYS[section]))})")
                if "file" in _PLAN_KEYS[section] and "file" not in item:
                    raise ValueError(f"{pf}: [{section}] file: required key missing")
                if "file" in item and item["file"] not in files:
                    raise ValueError(f"{pf}: [{section}] file: {item['file']!r} not in {folder}")
            plan[section] = value
    gb = plan["gearbox"]
    if gb:
        src = (folder / gb.get("stiffness_from", "")).resolve()
        if "stiffness_from" not in gb or not src.is_file():
            raise ValueError(f"{pf}: [gearbox] stiffness_from: a scenario file with the "
                             f"gearboxes' [drives] gear_stiffness_nm_rad is required "
                             f"({src} not found)")
        scales = gb.get("scales", [0.0, 1.0, 0.1])
        if not scales or any(not isinstance(x, int | float) or x < 0 for x in scales):
            raise ValueError(f"{pf}: [gearbox] scales: a list of factors >= 0 (0: rigid)")
        gb["stiffness_from"] = src
        gb["scales"] = [float(x) for x in scales]
    named = {t["file"] for t in plan["table1"] + plan["table3"]}
    for key in ("soak", "payload_left", "electrode"):
        if plan[key]:
            named.add(plan[key]["file"])
    plan["extra"] = [{"file": f, "label": Path(f).stem} for f in files if f not in named]
    plan["folder"] = folder
    return plan
