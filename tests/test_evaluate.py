"""vcs evaluate: the plan, the scoring helpers, the added testbed elements, the reduced set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drake_plant.evaluation import checks, tasks
from drake_plant.evaluation import evaluate as E
from drake_plant.evaluation.plan import load_plan
from drake_plant.evaluation.report import (
    false_alarm_table,
    gearbox_table,
    payload_table,
    table1,
    table4,
)

PAPER = Path(__file__).resolve().parent.parent / "scenarios" / "paper"


def _coll(detected=True, delay=0.01, axes=(1, 2), onset=1.0):
    return {"onset_time": onset, "obstacle": "box", "detected": detected,
            "detection_time": onset + delay if detected else None,
            "detection_delay": delay if detected else None, "axes_detected": list(axes),
            "peak_contact_force": 100.0}


def _test_row(table=1, basic=None, adaptive=None, **kw):
    row = {"table": table, "label": "t", "name": "t", "file": "t.toml", "events": [],
           "duration_s": 10.0,
           "basic": {"collisions": [basic or _coll(delay=0.02)], "false_alarms": []},
           "adaptive": {"collisions": [adaptive or _coll(delay=0.005)], "false_alarms": []}}
    row.update(kw)
    return row


def test_paper_plan_names_the_section_6_tests_and_the_extra_runs():
    plan = load_plan(PAPER)
    assert [t["file"] for t in plan["table1"]] == ["tb_eos.toml", "tb_nr.toml", "lr_eos.toml",
                                                   "lr_nr.toml"]
    assert [t["paper_dt_adapt_s"] for t in plan["table3"]] == [0.036, 0.022, 0.076]
    assert plan["soak"]["file"] == "soak.toml"
    assert plan["electrode"]["segment"] == "up from weld"
    # issue 14: the mid-move push, an extra test (every column, no paper number)
    assert plan["extra"] == [{"file": "pushed_foam.toml", "label": "pushed_foam"}]


def test_paper_soak_lasts_an_hour_with_friction_falling_30_percent():
    from drake_plant.plant.drives import DriveSettings
    from drake_plant.scenario import load_scenario

    sc = load_scenario(PAPER / "soak.toml")
    assert sc.run.duration_s >= 3600.0
    assert not sc.obstacles
    d = sc.drives
    s = DriveSettings(0, np.zeros(1), np.zeros(1), 0.05, d.warmup_factor_start,
                      d.warmup_tau_s, d.drift_per_hour, 1)
    fall = 1.0 - s.warmup_factor(3600.0) / s.warmup_factor(0.0)
    assert 0.28 < fall < 0.32
    assert d.noise_rms_a > 0
    assert sc.model_error.payload_declared_kg != 12.0


def test_plan_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="not a folder"):
        load_plan(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="no scenario files"):
        load_plan(tmp_path)
    (tmp_path / "a.toml").write_text((PAPER / "tb_nr.toml").read_text())
    (tmp_path / "evaluation.toml").write_text('[[table1]]\nfile = "a.toml"\nspeed = 1\n')
    with pytest.raises(ValueError, match="speed: unknown key"):
        load_plan(tmp_path)
    (tmp_path / "evaluation.toml").write_text('[[table1]]\nfile = "b.toml"\n')
    with pytest.raises(ValueError, match="'b.toml' not in"):
        load_plan(tmp_path)
    (tmp_path / "evaluation.toml").write_text('[tables]\n')
    with pytest.raises(ValueError, match=r"\[tables\]: unknown section"):
        load_plan(tmp_path)


def test_the_gearbox_study_takes_its_stiffness_from_a_scenario_file(tmp_path):
    plan = load_plan(PAPER)
    gb = plan["gearbox"]
    assert gb["file"] == "mat_paper_cardboard.toml" and gb["scales"] == [0.0, 1.0, 0.1]
    assert gb["stiffness_from"] == (PAPER.parent / "elastic.toml").resolve()
    (tmp_path / "a.toml").write_text((PAPER / "tb_nr.toml").read_text())
    (tmp_path / "evaluation.toml").write_text(
        '[gearbox]\nfile = "a.toml"\nstiffness_from = "nowhere.toml"\n')
    with pytest.raises(ValueError, match=r"\[gearbox\] stiffness_from: .*nowhere.toml"):
        load_plan(tmp_path)
    (tmp_path / "evaluation.toml").write_text(
        '[gearbox]\nfile = "a.toml"\nstiffness_from = "a.toml"\nscales = [1.0, -0.5]\n')
    with pytest.raises(ValueError, match=r"\[gearbox\] scales"):
        load_plan(tmp_path)


def test_gearbox_table_has_a_row_per_stiffness_with_impact_peak_and_every_detector():
    def det(delay):
        return {"collisions": [_coll(delay=delay)], "false_alarms": []}

    rows = [{"scale": s, "gear_stiffness_nm_rad": [s * 6.7e5, s * 2.5e4],
             "impact_peak_n": peak, "impact_window_s": 0.03, "peak_force_n": peak + 100,
             "basic": det(0.012), "adaptive": det(0.013), "envelope": det(0.013),
             "observer": det(0.002)} for s, peak in ((0.0, 1966.0), (1.0, 1424.0),
                                                   (0.1, 1194.0))]
    lines = gearbox_table({"gearbox": {"rows": rows}})
    assert "first 30 ms" in lines[0] and len(lines) == 2 + 3
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines[2:]]
    assert [c[0] for c in cells] == ["rigid", "1 x catalogue", "0.1 x catalogue"]
    assert [c[2] for c in cells] == ["1966", "1424", "1194"]
    assert cells[1][1] == "6.7e+05, 2.5e+04" and cells[0][1] == "–"
    assert cells[2][4:8] == ["12 ms", "13 ms", "13 ms", "2 ms"]


def test_folder_without_plan_makes_every_scenario_a_test(tmp_path):
    (tmp_path / "a.toml").write_text((PAPER / "tb_nr.toml").read_text())
    plan = load_plan(tmp_path)
    assert plan["extra"] == [{"file": "a.toml", "label": "a"}]
    assert plan["soak"] is None


def test_cli_reports_a_bad_folder_with_status_2(tmp_path, capsys):
    from vcs_cli import main

    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_reduction_is_percent_of_the_basic_time():
    assert checks.reduction_pct(0.106, 0.026) == pytest.approx(75.47, abs=0.01)
    assert checks.reduction_pct(None, 0.01) is None
    assert checks.reduction_pct(0.02, None) is None


def test_table1_row_has_ours_and_the_papers_numbers():
    ev = {"tests": [_test_row(paper_dt_adapt_s=0.026, paper_dt_basic_s=0.106,
                              paper_reduction_pct=75.5)]}
    row = table1(ev)[2]
    assert row.split("|")[2:8] == [" 0.005 ", " 0.020 ", " 75.0 ", " 0.026 ", " 0.106 ",
                                   " 75.5 "]


def test_table4_marks_detecting_axes_ours_and_papers():
    ev = {"tests": [_test_row(table=3, adaptive=_coll(axes=(2, 6)),
                              paper_axes_adapt=[2, 3, 4, 5, 6])]}
    lines = table4(ev)
    assert lines[2].endswith("| – | ● | – | – | – | ● |")
    assert lines[3].endswith("| – | ● | ● | ● | ● | ● |")


def test_check_finds_misses_and_false_alarms():
    ok = {"tests": [_test_row()], "soak": {"adaptive": {"false_alarms": []}}}
    assert checks.all_detected_no_false_alarm(ok) == []
    missed = {"tests": [_test_row(basic=_coll(detected=False))]}
    assert "basic missed" in checks.all_detected_no_false_alarm(missed)[0]
    soak_fa = {"tests": [], "soak": {"adaptive": {"false_alarms": [{"time": 5.0, "axes": [2]}]}}}
    assert "soak: 1 false alarms" in checks.all_detected_no_false_alarm(soak_fa)[0]


def test_check_covers_the_envelope_sensor_where_it_ran():
    """The envelope column is checked as the adaptive one: a miss in a test or on the
    electrode, a false alarm in a test or the soak, the largest payload error unflagged."""
    env_ok = {"collisions": [_coll()], "false_alarms": []}
    ok = {"tests": [_test_row(envelope=env_ok)], "soak": {"envelope": {"false_alarms": []}}}
    assert checks.all_detected_no_false_alarm(ok) == []
    missed = {"tests": [_test_row(envelope={"collisions": [_coll(detected=False)],
                                            "false_alarms": []})]}
    assert "envelope missed" in checks.all_detected_no_false_alarm(missed)[0]
    fa = {"tests": [_test_row(envelope={"collisions": [_coll()],
                                        "false_alarms": [{"time": 2.0, "axes": [1]}]})]}
    assert "envelope: 1 false alarms" in checks.all_detected_no_false_alarm(fa)[0]
    soak = {"tests": [], "soak": {"envelope": {"false_alarms": [{"time": 5.0, "axes": [2]}]}}}
    assert "false alarms of the envelope sensor" in checks.all_detected_no_false_alarm(soak)[0]
    electrode = {"tests": [], "electrode": {
        "adaptive": env_ok, "envelope": {"collisions": [_coll(detected=False)]}}}
    assert checks.all_detected_no_false_alarm(electrode) == ["electrode: envelope missed it"]
    payload = {"tests": [], "payload_left": [{"added_kg": 3.0, "adaptive": env_ok,
                                              "envelope": {"collisions": [
                                                  _coll(detected=False)]}}]}
    assert "not flagged by the envelope sensor" in \
        checks.all_detected_no_false_alarm(payload)[0]


def test_reaction_table_has_the_electrode_stopped_by_the_envelope_sensor():
    from drake_plant.evaluation.report import reaction_table

    ev = {"tests": [], "electrode": {"none_peak_force_n": 951.0, "stop_peak_force_n": 106.0,
                                     "stop_collisions": [_coll(delay=0.065)],
                                     "stop_envelope_peak_force_n": 80.0,
                                     "stop_envelope_collisions": [_coll(delay=0.055)]}}
    lines = reaction_table(ev)
    assert lines[-1] == ("| electrode (spring force), envelope sensor in the loop | 951 | 80 | "
                         "55 ms | – | – |")
    assert lines[-2].startswith("| electrode (spring force) | 951 | 106 | 65 ms")


def test_tasks_run_in_order_and_follow_ups_jump_the_queue():
    order = []

    def follow_ups(key):
        return [("urgent", order.append, ("urgent",))] if key == "a" else []

    results = E.run_tasks([("a", order.append, ("a",)), ("b", order.append, ("b",))],
                          follow_ups, workers=1)
    assert order == ["a", "urgent", "b"]
    assert set(results) == {"a", "b", "urgent"}


def test_a_failing_task_stops_the_evaluation_with_its_error():
    def boom():
        raise RuntimeError("drake said no")

    with pytest.raises(RuntimeError, match="drake said no"):
        E.run_tasks([("a", boom, ())], workers=1)


def test_replays_of_the_basic_sensor_run_with_alpha_1():
    from vcs_fmu import SensorParams

    p = SensorParams(n_joints=2, alpha=1.2)
    assert tasks.replay_params(p, "basic").alpha == 1.0
    assert tasks.replay_params(p, "adaptive").alpha == 1.2
    assert tasks.replay_params(p, "adaptive").cycle_envelope        # the default sensor
    assert not tasks.replay_params(p, "paper").cycle_envelope      # the paper's
    assert not tasks.replay_params(p, "basic").cycle_envelope


def test_the_envelope_mode_is_the_adaptive_sensor_with_the_cycle_envelope():
    from vcs_fmu import SensorParams

    p = SensorParams(n_joints=2, alpha=1.2)
    env = tasks.replay_params(p, "envelope")
    assert env.cycle_envelope and env.alpha == 1.2
    assert env == p                                   # the envelope is on by default
    assert tasks.replay_params(p, "paper") == p.paper()
    assert list(tasks.SENSOR_MODES) == ["basic", "paper", "adaptive", "envelope"]
    assert tasks.SENSOR_MODES["envelope"][0] and not tasks.SENSOR_MODES["basic"][0]


def test_envelope_standby_says_whether_and_when_it_stood_down():
    from vcs_fmu import SensorParams

    on = SensorParams(n_joints=2, cycle_envelope=True)
    sb = np.zeros(100, bool)
    assert tasks.envelope_standby(on, sb, 0.001) == {"stood_down": False, "first_time_s": None,
                                                     "standby_s": 0.0}
    sb[40:60] = True
    got = tasks.envelope_standby(on, sb, 0.001, t0=1.0)
    assert got["stood_down"] and got["first_time_s"] == pytest.approx(1.040)
    assert got["standby_s"] == pytest.approx(0.020)
    assert tasks.envelope_standby(SensorParams(n_joints=2).paper(), sb, 0.001) is None


def test_tables_have_an_envelope_column_beside_basic_adaptive_observer():
    row = _test_row(envelope={"collisions": [_coll(delay=0.003)],
                              "false_alarms": [{"time": 2.0, "axes": [1]}]},
                    observer={"collisions": [_coll(delay=0.004)], "false_alarms": []})
    t1 = table1({"tests": [row]})
    assert "default sensor DT (s)" in t1[0] and t1[2].rstrip(" |").endswith("0.003")
    fa = false_alarm_table({"tests": [row]})
    assert fa[0] == "| Run | simulated (s) | basic | paper | adaptive | envelope | observer |"
    assert fa[2] == "| t | 10.0 | 0 | – | 0 | 1 | 0 |"          # (no run of the paper's)
    pay = payload_table({"payload_left": [{"added_kg": 3.0, "meta": {}, **row}]})
    assert "envelope" in pay[0] and pay[2].count("flagged after 3 ms") == 1


@pytest.mark.slow
def test_recording_in_chunks_equals_the_testbed_run():
    from drake_plant.evaluation.runs import record
    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import build_testbed, run_testbed

    sc = load_scenario(PAPER / "tb_nr.toml")
    sc.run.cycles = 3.6                    # the box is hit in cycle 4
    rec = record(sc, chunk_s=0.7)
    sc.reaction.mode = "none"
    res = run_testbed(build_testbed(sc, None))
    np.testing.assert_array_equal(rec.time, res.signals["time"])
    np.testing.assert_array_equal(rec.measured_current, res.signals["measured_current"])
    np.testing.assert_array_equal(rec.velocity, res.signals["encoder_velocity"])


@pytest.mark.slow
def test_replay_flags_equal_the_in_loop_sensor_one_sample_earlier():
    from drake_plant.evaluation.runs import record
    from drake_plant.scenario import load_scenario

    sc = load_scenario(PAPER / "tb_nr.toml")
    sc.run.cycles = 3.6                    # learning, Set, then the box in cycle 4
    offline = record(sc)
    in_loop = record(sc, sensor="python", adaptive=True, reaction="none")
    np.testing.assert_array_equal(in_loop.measured_current, offline.measured_current)
    trace, _ = tasks.replay(offline, "adaptive", "python")
    assert trace.collision.any()
    np.testing.assert_array_equal(in_loop.collision[1:], trace.collision[:-1])


@pytest.mark.slow
def test_stuck_electrode_pulls_from_the_attach_time_and_tears_at_the_break_force():
    from drake_plant.evaluation.runs import StuckElectrode, record
    from drake_plant.scenario import load_scenario

    sc = load_scenario(PAPER / "electrode.toml")
    sc.run.cycles = 1.0
    t_attach = tasks.segment_time(sc, 1, "up from weld")
    rec = record(sc, electrode=StuckElectrode(attach_time_s=t_attach, break_force_n=300.0))
    f = rec.force[:, rec.force_names.index("stuck_electrode")]
    assert f[rec.time < t_attach - 1e-9].max() == 0.0
    assert 250.0 < f.max() <= 300.0
    t_break = rec.meta["electrode_break_time_s"]
    assert f[rec.time > t_break + 0.002].max() == 0.0
    assert rec.events[0]["obstacle"] == "stuck_electrode"
    assert rec.events[0]["onset_time"] >= t_attach


@pytest.mark.slow
def test_workpiece_left_in_the_gripper_raises_the_gravity_current():
    from drake_plant.evaluation.runs import PayloadChange, record
    from drake_plant.scenario import load_scenario

    sc = load_scenario(PAPER / "payload_left.toml")
    sc.run.cycles = 1.0
    t = tasks.segment_time(sc, 1, "down to place dwell")
    base = record(sc)
    heavy = record(sc, payload=PayloadChange(time_s=t, added_kg=6.0))
    k = int(t / base.dt) + 150                 # 0.15 s into the dwell
    before = np.abs(base.measured_current[k, 1])
    after = np.abs(heavy.measured_current[k, 1])
    assert after > before + 1.0                # axis 2 carries the extra 6 kg
    np.testing.assert_array_equal(heavy.model_current, base.model_current)
    assert heavy.events[-1]["onset_time"] == t


@pytest.mark.slow
def test_reduced_evaluation_detects_every_collision_without_false_alarm(tmp_path):
    ev = E.evaluate(PAPER, tmp_path, reduced=True)
    assert checks.all_detected_no_false_alarm(ev) == []
    assert len(ev["tests"]) == 2 and ev["soak"]["adaptive"]["false_alarms"] == []
    for t in ev["tests"]:
        assert t["adaptive"]["collisions"][0]["detected"]
        assert t["basic"]["collisions"][0]["detected"]
    assert any(c["detected"] for c in ev["electrode"]["adaptive"]["collisions"])
    report = (tmp_path / "report.md").read_text()
    assert "## Table 1" in report and "## Table 3" in report
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["tests"][0]["name"] == ev["tests"][0]["name"]
    runs = tmp_path / "runs" / ev["tests"][0]["name"]
    assert (runs / "adaptive" / "result.json").is_file()
    basic = json.loads((runs / "basic" / "result.json").read_text())
    assert basic["sensor_params"]["alpha"] == 1.0 and not basic["adaptation"]["requested"]
    assert basic["envelope_standby"] is None
    # the envelope sensor: the adaptive one plus the cycle envelope, on every test
    env = json.loads((runs / "envelope" / "result.json").read_text())
    assert env["sensor_params"]["cycle_envelope"] and env["adaptation"]["requested"]
    assert isinstance(env["envelope_standby"]["stood_down"], bool)
    for x in [*ev["tests"], ev["electrode"], *ev["payload_left"], ev["soak"]]:
        assert x["envelope"]["false_alarms"] == []
    for t in ev["tests"]:
        assert t["envelope"]["collisions"][0]["detected"]
    assert "envelope_standby" in ev["soak"]["envelope"]
    assert "| basic | paper | adaptive | envelope | observer |" in report
