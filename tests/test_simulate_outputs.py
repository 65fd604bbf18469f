"""Outputs of ``vcs simulate``: the trace as numpy would write it, plots that show the
collisions, a folder that appears whole or not at all, a summary that says what ran."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from drake_plant import plots as contact_plots
from drake_plant import simulate as sim
from drake_plant.scenario import load_scenario
from drake_plant.simulate import simulate_scenario
from vcs_fmu import plots
from vcs_fmu.tracefile import write_csv

SCEN = Path(__file__).resolve().parent.parent / "scenarios"


def _default_short(cycles: float):
    """The default scenario with its box placed in cycle 1 (a collision at about 3.9 s)."""
    sc = load_scenario(SCEN / "default.toml")
    for ob in sc.obstacles:
        ob.place_cycle = 1
    sc.run.update(dict(cycles=cycles))
    return sc


@pytest.fixture(scope="module")
def default_run():
    """One short run of the default scenario (C sensor) with its collision."""
    return simulate_scenario(_default_short(0.75), sensor="c", out_dir=None, plots=False,
                             write_trace=False)


def test_trace_csv_is_what_numpy_savetxt_writes_for_the_default_scenario_columns(
        default_run, tmp_path):
    _result, res, tb = default_run
    names, data = sim.trace_columns(tb, res)
    assert len(names) == data.shape[1] and data.shape[0] == len(res.signals["time"])
    old = io.StringIO()
    np.savetxt(old, data, delimiter=",", header=",".join(names), comments="", fmt="%.7g")
    # small blocks: the block boundaries are crossed many times
    sim.write_trace_csv(tmp_path / "trace.csv", tb, res, rows_per_block=777)
    assert (tmp_path / "trace.csv").read_text() == old.getvalue()


def test_csv_block_writer_formats_special_values_as_numpy_does(tmp_path):
    data = np.array([[0.0, -0.0, np.nan, np.inf, -np.inf],
                     [1e-300, 123456789.0, -1.5e-7, 0.1, 2.0 / 3.0]])
    old = io.StringIO()
    np.savetxt(old, data, delimiter=",", header="a,b,c,d,e", comments="", fmt="%.7g")
    write_csv(tmp_path / "x.csv", list("abcde"), data, rows_per_block=1)
    assert (tmp_path / "x.csv").read_text() == old.getvalue()


def test_every_collision_has_its_zoom_panel_and_the_whole_run_stops_after_the_last_event(
        default_run):
    result, res, tb = default_run
    (col,) = result["collisions"]
    assert col["detected"]
    fig = plots.joint_figure(res.signals, result, "t", tb.duration_s, joint=0)
    top, *zooms = fig.axes
    assert len(zooms) == 1
    t0, t1 = zooms[0].get_xlim()
    assert t0 < col["onset_time"] < col["detection_time"] < t1 <= t0 + 1.5
    assert "zoom: collision 1" in zooms[0].get_title()
    last = max(m.time for m in plots.event_markers(result, res.signals))
    assert top.get_xlim()[1] == pytest.approx(last + plots.AFTER_LAST_EVENT_S)
    assert top.get_xlim()[1] < tb.duration_s and "shown to" in top.get_title()
    # the legend sits right of the data, not over it
    fig.canvas.draw()
    legend = top.get_legend().get_window_extent()
    assert legend.x0 >= top.get_window_extent().x1
    fig.clf()


def _synthetic(onsets, duration_s=10.0, n=2):
    t = np.arange(int(duration_s / 1e-3)) * 1e-3
    sig = {"time": t, "residue": np.zeros((t.size, n)), "threshold": np.ones((t.size, n)),
           "threshold_ident": np.ones((t.size, n)), "collision": np.zeros((t.size, n)),
           "joint_state": np.zeros((t.size, n)), "contact_force": np.zeros((t.size, 1)),
           "measured_current": np.zeros((t.size, n)), "model_current": np.zeros((t.size, n))}
    result = {"collisions": [dict(onset_time=o, obstacle="box", detected=True,
                                  detection_time=o + 0.01, detection_delay=0.01)
                             for o in onsets],
              "false_alarms": [], "adaptation": {}}
    return sig, result


@pytest.mark.parametrize("onsets", [[], [2.0], [2.0, 5.5, 7.0]])
def test_one_zoom_panel_per_collision_in_both_figures(onsets):
    sig, result = _synthetic(onsets)
    fig = plots.joint_figure(sig, result, "t", 10.0, joint=1)
    assert len(fig.axes) == 1 + len(onsets)
    titles = [ax.get_title() for ax in fig.axes[1:]]
    assert titles == [f"zoom: collision {k + 1} with box at {o:.3f} s, detected after 10 ms"
                      for k, o in enumerate(onsets)]
    fig.clf()
    fig = contact_plots.contact_force_figure(sig, result, ["box"], "t", 10.0)
    assert len(fig.axes) == 2 + len(onsets)
    fig.clf()
    if not onsets:      # nothing happened: the whole run is shown
        assert plots.shown_until(plots.event_markers(result, sig), 10.0) == 10.0


def test_minmax_decimation_keeps_every_peak_and_bounds_the_points():
    t = np.arange(100_000) * 1e-3
    y = np.sin(t)
    y[31_337] = 50.0
    y[77_001] = -40.0
    td, yd = plots.minmax_decimate(t, y, 1000)
    assert len(td) <= 1001 and np.all(np.diff(td) >= 0)
    assert yd.max() == 50.0 and yd.min() == -40.0
    both = plots.minmax_decimate(t, np.column_stack([y, -y]), 1000)[1]
    assert both[:, 0].max() == 50.0 and both[:, 1].max() == 40.0
    odd = plots.minmax_decimate(t[:99_999], y[:99_999], 999)[1]      # a shorter last bucket
    assert len(odd) <= 1000 and odd.max() == 50.0 and odd.min() == -40.0
    short = y[:10]
    assert plots.minmax_decimate(t[:10], short, 1000)[1] is short


def _tiny():
    sc = load_scenario(SCEN / "default.toml")
    sc.run.update(dict(cycles=0.03))
    sc.obstacles = []  # the box comes in cycle 4: a run this short refuses it
    return sc


def _interrupt_inside_plots(monkeypatch):
    def half_written(out, *args, **kwargs):
        (out / "joint1.png").write_bytes(b"\x89PNG half")
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "write_plots", half_written)


def test_outputs_written_on_two_cores_are_the_files_one_core_writes(tmp_path, monkeypatch):
    sc = load_scenario(SCEN / "default.toml")
    sc.run.update(dict(cycles=0.3))
    sc.obstacles = []
    _result, res, tb = simulate_scenario(sc, sensor="c", out_dir=None, plots=False,
                                         write_trace=False)
    result = {"collisions": [], "false_alarms": []}
    written = {}
    for jobs in ("1", "2"):
        monkeypatch.setenv("VCS_OUTPUT_JOBS", jobs)
        out = tmp_path / jobs
        out.mkdir()
        paths = sim.write_outputs(out, tb, res, result)
        assert sorted(p.name for p in paths) == sorted(p.name for p in out.iterdir())
        written[jobs] = {p.name: p.read_bytes() for p in paths if p.suffix != ".json"}
    assert len(written["1"]) == tb.n_joints + 2         # trace, joint plots, contact force
    assert written["1"] == written["2"]


def test_an_interrupt_while_writing_leaves_no_folder(tmp_path, monkeypatch):
    _interrupt_inside_plots(monkeypatch)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        simulate_scenario(_tiny(), sensor="c", out_dir=out)
    assert list(tmp_path.iterdir()) == []         # neither the folder nor a temporary one


def test_an_interrupt_while_writing_leaves_the_earlier_result_untouched(tmp_path, monkeypatch):
    out = tmp_path / "run"
    first, _res, _tb = simulate_scenario(_tiny(), sensor="c", out_dir=out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"result.json", "trace.csv", "joint1.png", "contact_force.png"} <= set(before)
    _interrupt_inside_plots(monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        simulate_scenario(_tiny(), sensor="c", out_dir=out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    assert json.loads((out / "result.json").read_text())["duration"] == first["duration"]


def test_the_command_reports_an_interrupt_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    from vcs_cli import main

    _interrupt_inside_plots(monkeypatch)
    path = tmp_path / "tiny.toml"
    path.write_text(f"extends = {str(SCEN / 'default.toml')!r}\nobstacles = []\n"
                    "[run]\ncycles = 0.03\n")
    code = main(["simulate", str(path), "--sensor", "c", "--out", str(tmp_path / "o"),
                 "--quiet"])
    assert code == 130 and "interrupted" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_an_unusable_output_folder_is_one_error_before_the_run(tmp_path, capsys):
    from vcs_cli import main

    (tmp_path / "file").write_text("x")
    code = main(["simulate", str(SCEN / "default.toml"), "--out", str(tmp_path / "file" / "o"),
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("vcs simulate: error: ") and err.count("\n") == 1
    assert "is a file" in err


def test_summary_says_what_happened(default_run):
    from vcs_fmu.results import summary_lines

    result, _res, _tb = default_run
    first = sim.summary(result)[0]
    assert "simulated on the testbed with the c sensor in the loop" in first
    assert "replayed" not in first
    replayed = {k: v for k, v in result.items() if k != "testbed"}
    assert "replayed through the c sensor" in summary_lines(replayed)[0]
    assert "simulated/replayed" not in " ".join(sim.summary(result) + summary_lines(replayed))


def test_plot_modules_leave_the_users_matplotlib_backend_alone(tmp_path):
    import subprocess
    import sys

    png = str(tmp_path / "x.png")
    code = ("import matplotlib; matplotlib.use('pdf')\n"
            "import drake_plant.evaluation.report, drake_plant.plots, vcs_fmu.plots as p\n"
            f"fig, ax = p.subplots(figsize=(2, 2)); ax.plot([0, 1]); fig.savefig({png!r})\n"
            "assert matplotlib.get_backend() == 'pdf', matplotlib.get_backend()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "x.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
