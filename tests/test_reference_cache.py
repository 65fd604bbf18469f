"""The cache of cycle references (per process, and on disk for every process): a hit is the
reference solved afresh, and whatever the reference depends on is in its key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from drake_plant.evaluation import campaign as C
from drake_plant.evaluation.runs import scenario_copy
from drake_plant.plant import reference_cache
from drake_plant.plant.trajectory import build_reference
from drake_plant.scenario import load_scenario, per_joint
from drake_plant.testbed import cycle_reference, load_arm

ROOT = Path(__file__).resolve().parent.parent
QUICK_BOX = ROOT / "scenarios" / "quick_box.toml"
TINY = ROOT / "scenarios" / "campaigns" / "tiny.toml"


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VCS_CACHE", str(tmp_path / "cache"))     # an empty disk cache
    reference_cache.clear()
    before = reference_cache.enabled(True)
    yield
    reference_cache.enabled(before)
    reference_cache.clear()


def _solved_afresh(sc, arm):
    home = np.radians(per_joint("home", sc.program.home_deg, arm.plant.num_velocities()))
    return build_reference(sc.moves, home, arm.drives, arm.kinematics, sc.run.time_step_s,
                           str(sc.path) + ":")


def _same(a, b) -> bool:
    return (a.dt == b.dt and a.segments == b.segments
            and all(np.array_equal(getattr(a, f), getattr(b, f))
                    for f in ("q", "qd", "qdd", "tcp_m")))


def test_a_cached_reference_is_the_reference_solved_afresh(fresh_cache):
    sc = load_scenario(QUICK_BOX)
    arm = load_arm(sc)
    first = cycle_reference(sc, arm, sc.run.time_step_s)
    first.q[:] = 0.0                          # a caller's change stays the caller's
    second = cycle_reference(sc, load_arm(sc), sc.run.time_step_s)
    assert reference_cache.stats() == {"hits": 1, "disk_hits": 0, "misses": 1, "entries": 1}
    assert _same(second, _solved_afresh(sc, arm))


def test_another_process_reads_the_reference_one_solved_from_the_disk(fresh_cache):
    """A reference solved once is read back by the next process (here: the process cache
    emptied) from the disk, equal to the bit, without solving it again; a file that cannot
    be read is solved again."""
    sc = load_scenario(QUICK_BOX)
    arm = load_arm(sc)
    cycle_reference(sc, arm, sc.run.time_step_s)
    reference_cache.clear()                   # a new worker: nothing in its memory
    again = cycle_reference(sc, load_arm(sc), sc.run.time_step_s)
    assert reference_cache.stats() == {"hits": 0, "disk_hits": 1, "misses": 0, "entries": 1}
    assert _same(again, _solved_afresh(sc, arm))
    (stored,) = (Path(reference_cache.disk_file("x")).parent).glob("*.pickle")
    stored.write_bytes(b"not a reference")    # a damaged file
    reference_cache.clear()
    third = cycle_reference(sc, load_arm(sc), sc.run.time_step_s)
    assert reference_cache.stats()["misses"] == 1
    assert _same(third, _solved_afresh(sc, arm))


@pytest.mark.parametrize("section,values", [
    ("arm", {"tcp_offset_m": [0.0, 0.0, -0.25]}),      # the kinematics (TCP)
    ("arm", {"base_xyz_m": [0.0, 0.05, 0.8]}),         # the kinematics (base weld)
    ("run", {"time_step_s": 0.002}),                   # dt
])
def test_a_scenario_differing_in_what_the_reference_depends_on_is_solved_apart(
        fresh_cache, section, values):
    sc = load_scenario(QUICK_BOX)
    base = cycle_reference(sc, load_arm(sc), sc.run.time_step_s)
    other = scenario_copy(sc, **{section: values})
    arm = load_arm(other)
    ref = cycle_reference(other, arm, other.run.time_step_s)
    assert reference_cache.stats()["misses"] == 2
    assert _same(ref, _solved_afresh(other, arm)) and not _same(ref, base)


def test_a_move_s_speed_and_the_drives_limits_are_in_the_key():
    sc = load_scenario(QUICK_BOX)
    arm = load_arm(sc)
    home = np.radians(sc.program.home_deg)
    args = (home, arm.drives, arm.kinematics, 0.001, "x:")
    key = reference_cache.key_of(sc.moves, *args)
    assert key == reference_cache.key_of(sc.moves, *args)
    faster = [dataclasses.replace(m) for m in sc.moves]
    faster[1].speed_m_s *= 1.0 + 1e-12
    assert reference_cache.key_of(faster, *args) != key
    slower_joint = dataclasses.replace(arm.drives, max_vel_rad_s=arm.drives.max_vel_rad_s * 0.9)
    assert reference_cache.key_of(sc.moves, home, slower_joint, arm.kinematics, 0.001,
                                  "x:") != key
    assert reference_cache.key_of(sc.moves, home, arm.drives, arm.kinematics, 0.001,
                                  "y:") != key


def _rows_without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_a_campaign_case_gives_the_same_rows_cached_and_uncached(fresh_cache):
    campaign = C.load_campaign(TINY)
    reference_cache.enabled(False)
    uncached = C.run_case(campaign, 1)
    reference_cache.enabled(True)
    C.run_case(campaign, 0)                  # the same program: fills the cache
    cached = C.run_case(campaign, 1)
    assert reference_cache.stats()["hits"] == 1
    assert all(r["status"] == "ok" for r in cached["rows"])
    assert _rows_without_wall(cached["rows"]) == _rows_without_wall(uncached["rows"])
    drop = ("wall_s", "record_wall_s")
    assert ({k: v for k, v in cached["result"].items() if k not in drop}
            == {k: v for k, v in uncached["result"].items() if k not in drop})
