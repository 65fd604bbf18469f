"""The testbed case of issue 14: a contact that starts while the arm moves and does not keep
growing (``scenarios/paper/pushed_foam.toml``, run by ``vcs evaluate`` as an extra test).

What is checked is the case itself (the ground truth from Drake's contact results), not
which detector wins: a scored contact, starting mid-move with the arm at speed, whose
force falls back after the block has been brought up to speed, and no false alarm before
it in any sensor mode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pydrake")

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper" / "pushed_foam.toml"


@pytest.fixture(scope="module")
def recording():
    from drake_plant.evaluation.runs import record
    from drake_plant.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    return sc, record(sc)


def test_the_push_starts_while_the_arm_moves_and_does_not_keep_growing(recording):
    """One contact, scored (peak >= min_collision_force_n), in cycle 4 after the Set; at its
    onset the arm moves (joint speed at least a fifth of the largest of the cycle, path
    rate 1); 0.3 s later the force has fallen to under half of its peak (the block slides)."""
    sc, rec = recording
    events = rec.events
    assert len(events) == 1
    onset = events[0]["onset_time"]
    assert 3 * rec.period_s < onset < 4 * rec.period_s
    assert events[0]["peak_contact_force"] >= sc.run.min_collision_force_n
    k = int(round(onset / rec.dt))
    speed = np.linalg.norm(rec.velocity, axis=1)
    cycle = slice(int(round(2 * rec.period_s / rec.dt)), int(round(3 * rec.period_s / rec.dt)))
    assert speed[k] >= 0.2 * speed[cycle].max()
    if rec.path_rate is not None:
        assert rec.path_rate[k] > 0.99
    force = rec.force.max(axis=1)
    later = force[k + 300:k + 400]
    assert later.max() > 1.0                               # still in contact, pushing ...
    assert later.max() < 0.5 * events[0]["peak_contact_force"]   # ... with less force


def test_no_sensor_mode_raises_a_false_alarm_before_the_push(recording):
    """Basic, adaptive and envelope sensors replayed on the recording: no false alarm."""
    from drake_plant.evaluation.tasks import replay, score
    from drake_plant.sensors import SENSOR_MODES

    _, rec = recording
    for mode in SENSOR_MODES:
        trace, _ = replay(rec, mode, "c")
        _, false_alarms = score(rec, trace.collision)
        assert false_alarms == [], mode


def test_the_report_says_what_an_extra_test_is_from_its_scenario_description():
    """An extra test (table 0) gets a line with its scenario's description and every
    detector's DT; tests of the paper's tables do not."""
    from drake_plant.evaluation.report import extra_test_lines

    def mode(dt):
        c = {"detected": dt is not None, "detection_delay": dt, "axes_detected": [1]}
        return {"collisions": [c], "false_alarms": []}

    ev = {"tests": [
        {"table": 0, "file": "x.toml", "name": "x", "description": "a pushed block",
         "basic": mode(None), "adaptive": mode(0.017), "envelope": mode(0.012),
         "observer": mode(0.020)},
        {"table": 1, "file": "t.toml", "name": "t", "description": "paper test",
         "basic": mode(0.1), "adaptive": mode(0.02), "envelope": mode(0.02)}]}
    text = "\n".join(extra_test_lines(ev))
    assert "`x.toml`: a pushed block" in text
    assert "basic missed" in text and "envelope 12 ms" in text and "observer 20 ms" in text
    assert "paper test" not in text
    assert extra_test_lines({"tests": ev["tests"][1:]}) == []
