"""The FMU to the letter of FMI 2.0 and 3.0, for 1, 6 and 7 joints.

What a strict importer relies on: FMI 3 passes ``resourcePath`` as a native path (FMI 2 a
URI); ``doStep`` starts where the FMU is and never passes the stop time, with an error
naming the expected time; a step of any size is accepted (the model description says so)
and runs the samples of the ``dt`` clock it covers; the variable table is the one the
model description was built with; ``generationTool`` names the tool's version.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from support.fmu_traces import built_fmu, synthetic_trace

from fmu_build.build import build_fmu, find_c_compiler
from vcs_cli import main
from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.fmu_instance import FmuCoSimulation

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
VERSIONS = ["2", "3"]
JOINTS = [1, 6, 7]
#: Folder names a user's disk may hold: percent escapes that must stay literal in a
#: native path, spaces, characters a URI escapes, non-ASCII letters.
ODD_FOLDERS = ["a%20b", "a b", "100%", "x%2Fy%zz", "hash#semi;q?[b]", "ümlaut ñ €", "a+b&c=d"]


def _extract(fmu, folder):
    folder.mkdir(parents=True)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    return folder


def _model_description(fmu) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


# -- resources ---------------------------------------------------------------------------


@pytest.mark.parametrize("folder", ODD_FOLDERS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmu_extracted_under_any_folder_name_instantiates(tmp_path, tmp_path_factory,
                                                         fmi_version, folder):
    unzipdir = _extract(built_fmu(tmp_path_factory, fmi_version), tmp_path / folder / "fmu")
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), unzipdir=unzipdir) as fmu:
        fmu.set("measured_current", np.ones(6))
        fmu.set("model_current", np.ones(6))
        fmu.do_step(0.001)
        assert not fmu.get("collision_any")[0]


# -- communication points and stop time -----------------------------------------------------


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_do_step_refuses_a_point_the_fmu_has_not_reached(tmp_path_factory, fmi_version,
                                                         n_joints):
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version, n_joints)) as fmu:
        fmu.do_step(1e-3, t=0.0)
        with pytest.raises(FMICallException):
            fmu.do_step(1e-3, t=0.5)                      # a point ahead
        assert fmu.messages[-1][1] == "logStatusError"
        assert "expected 0.001" in fmu.messages[-1][2]
        with pytest.raises(FMICallException):
            fmu.do_step(1e-3, t=0.0)                      # the same point twice
        assert "expected 0.001" in fmu.messages[-1][2]
        fmu.do_step(1e-3, t=1e-3)                         # where the FMU is: fine


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_set_fmu_state_returns_to_its_time_and_the_point_may_repeat(tmp_path_factory,
                                                                    fmi_version, n_joints):
    trace = synthetic_trace(n_joints=n_joints, duration_s=0.2, collision_time_s=0.1,
                            collision_joints=(0,))
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version, n_joints)) as fmu:
        fmu.do_step(0.05)
        saved = fmu.get_state()
        runs = []
        for _ in range(2):
            fmu.set_state(saved, time=0.05)
            for k in range(50, 200):
                fmu.set("measured_current", trace.measured_current[k])
                fmu.set("model_current", trace.model_current[k])
                fmu.do_step(trace.dt)
            runs.append(fmu.get("residue"))
        np.testing.assert_array_equal(runs[0], runs[1])


def _initialized_until(path, fmi_version, stop_time) -> FmuCoSimulation:
    """An instance whose experiment has a stop time (FMI 2 setupExperiment, FMI 3
    enterInitializationMode)."""
    fmu = FmuCoSimulation(path, initialize=False)
    if fmi_version == "2":
        fmu.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
        fmu.fmu.enterInitializationMode()
    else:
        fmu.fmu.enterInitializationMode(startTime=0.0, stopTime=stop_time)
    fmu.fmu.exitInitializationMode()
    fmu._initialized = True
    return fmu


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_do_step_refuses_a_step_past_the_stop_time(tmp_path_factory, fmi_version, n_joints):
    path = built_fmu(tmp_path_factory, fmi_version, n_joints)
    with _initialized_until(path, fmi_version, 0.01) as fmu:
        for _ in range(9):
            fmu.do_step(0.001)
        with pytest.raises(FMICallException):
            fmu.do_step(0.002)                            # ends at 0.011 s
        assert fmu.messages[-1][1] == "logStatusError"
        assert "stop time 0.01" in fmu.messages[-1][2]
        fmu.do_step(0.001)                                # ends at the stop time: fine
        with pytest.raises(FMICallException):
            fmu.do_step(0.001)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_the_drake_fmu_system_steps_from_the_time_the_fmu_reached(fmi_version):
    """A Drake context that starts at 1 s steps the FMU (initialized at 0) one period per
    update from the FMU's own time: the same outputs as a context that starts at 0."""
    pytest.importorskip("pydrake")
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from vcs_fmu.drake import FmuSensorSystem

    builder = DiagramBuilder()
    sensor = builder.AddSystem(FmuSensorSystem(SensorParams(n_joints=2), fmi_version=fmi_version))
    measured = builder.AddSystem(ConstantVectorSource([1.0, 30.0]))
    model = builder.AddSystem(ConstantVectorSource([1.0, 1.0]))
    builder.Connect(measured.get_output_port(), sensor.get_input_port(0))
    builder.Connect(model.get_output_port(), sensor.get_input_port(1))
    diagram = builder.Build()
    residues = []
    for t0 in (0.0, 1.0):
        simulator = Simulator(diagram)
        simulator.get_mutable_context().SetTime(t0)
        simulator.AdvanceTo(t0 + 0.05)
        context = sensor.GetMyContextFromRoot(simulator.get_context())
        residues.append(sensor.get_residue_output_port().Eval(context))
    np.testing.assert_array_equal(residues[0], residues[1])
    assert abs(residues[0][1]) > 1.0


# -- step sizes ----------------------------------------------------------------------------


def _samples_before(t_end: float, dt: float) -> int:
    """Samples k of the dt clock with k dt < t_end (within 1e-6 dt): what a step ending at
    t_end has run (the rule the FMU documents)."""
    return max(0, math.ceil(t_end / dt - 1e-6))


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_steps_of_any_size_run_the_samples_they_cover_as_the_reference(
        tmp_path_factory, fmi_version, n_joints):
    trace = synthetic_trace(n_joints=n_joints, duration_s=1.5, collision_time_s=1.1,
                            collision_joints=(0,))
    dt = trace.dt
    rng = np.random.default_rng(n_joints)
    points = [0.0]
    while points[-1] < (trace.n_samples - 4) * dt:
        points.append(points[-1] + dt * rng.choice([1.0, 0.5, 2.5, 0.3, 3.0, 0.7, 1.25]))
    # a step's inputs are those of the first sample at or after its start; the samples it
    # covers see them held
    held = np.zeros(trace.n_samples, dtype=int)
    ends = []
    for t0, t1 in zip(points[:-1], points[1:], strict=True):
        end = t0 + (t1 - t0)
        first, last = _samples_before(t0, dt), _samples_before(end, dt)
        held[first:last] = min(first, trace.n_samples - 1)
        ends.append(last)
    n = ends[-1]
    ref = VirtualCollisionSensor(SensorParams(n_joints=n_joints)).run(
        trace.measured_current[held[:n]], trace.model_current[held[:n]])
    assert ref.collision.any()
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version, n_joints)) as fmu:
        for t0, t1, last in zip(points[:-1], points[1:], ends, strict=True):
            k = min(_samples_before(t0, dt), trace.n_samples - 1)
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.do_step(t1 - t0, t=t0)
            if last == 0:
                continue
            np.testing.assert_allclose(fmu.get("residue"), ref.residue[last - 1], rtol=0,
                                       atol=1e-9)
            np.testing.assert_array_equal(fmu.get("collision"), ref.collision[last - 1])
            np.testing.assert_array_equal(fmu.get("joint_state"), ref.joint_state[last - 1])


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_long_runs_of_equal_steps_keep_every_sample_in_its_step(tmp_path_factory,
                                                                 fmi_version):
    """Our own master counts time as t0 + k h, never as a sum of steps: far from t = 0
    (a start time of 1e5 s, where a sum of 1 ms steps drifts by microseconds of a sample
    within a second) every step still runs exactly its one sample, as the reference."""
    trace = synthetic_trace(duration_s=1.5, collision_time_s=1.1, collision_joints=(0,))
    ref = VirtualCollisionSensor(SensorParams()).run(trace.measured_current,
                                                     trace.model_current)
    assert ref.collision.any()
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), start_time=1e5) as fmu:
        for k in range(trace.n_samples):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.do_step(trace.dt)
            np.testing.assert_array_equal(fmu.get("collision"), ref.collision[k])
        np.testing.assert_allclose(fmu.get("residue"), ref.residue[-1], rtol=0, atol=1e-9)
        assert fmu.time == 1e5 + trace.n_samples * trace.dt


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_model_description_declares_the_step_sizes_it_accepts(tmp_path, fmi_version,
                                                              n_joints):
    path = build_fmu(tmp_path / "s.fmu", n_joints=n_joints, fmi_version=fmi_version,
                     params=SensorParams(n_joints=n_joints, dt=0.002))
    cs = _model_description(path).find("CoSimulation")
    assert cs.get("canHandleVariableCommunicationStepSize") == "true"
    if fmi_version == "3":
        assert float(cs.get("fixedInternalStepSize")) == 0.002
    else:
        assert cs.get("fixedInternalStepSize") is None     # not an FMI 2 attribute


def _switch_table(fmi_version, n_joints, switch_time, stop_time):
    """Inputs a master reads: the measured current of joint 1 steps up at switch_time
    (an input event: the time appears twice)."""
    times = [0.0, switch_time, switch_time, stop_time]
    level = [1.0, 1.0, 40.0, 40.0]
    if fmi_version == "3":
        sig = np.zeros(4, dtype=[("time", float), ("measured_current", float, (n_joints,)),
                                 ("model_current", float, (n_joints,))])
        sig["measured_current"] = 1.0
        sig["measured_current"][:, 0] = level
        sig["model_current"] = 1.0
    else:
        cols = [("time", float)] + [(f"{s}[{j + 1}]", float) for s in
                                    ("measured_current", "model_current")
                                    for j in range(n_joints)]
        sig = np.zeros(4, dtype=cols)
        for j in range(n_joints):
            sig[f"measured_current[{j + 1}]"] = level if j == 0 else 1.0
            sig[f"model_current[{j + 1}]"] = 1.0
    sig["time"] = times
    return sig


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_a_master_may_shorten_steps_at_input_events_and_the_stop_time(
        tmp_path_factory, fmi_version, n_joints):
    """fmpy, as fmusim, ends a step early at an input event between two samples and at a
    stop time off the sample grid: no error, and on the grid the same outputs as when the
    event falls on the next sample (the sample at 0.011 s sees the new input either way)."""
    path = built_fmu(tmp_path_factory, fmi_version, n_joints)
    runs = []
    for switch in (0.0105, 0.011):
        res = simulate_fmu(str(path), input=_switch_table(fmi_version, n_joints, switch,
                                                          0.0337),
                           output=["residue", "collision_any"] if fmi_version == "3" else
                           ["residue[1]", "collision_any"], stop_time=0.0337,
                           output_interval=0.001, validate=False)
        assert res["time"][-1] == pytest.approx(0.0337)
        assert np.isclose(res["time"], 0.0105).any() == (switch == 0.0105)   # shortened
        on_grid = np.isclose(res["time"] * 1000, np.round(res["time"] * 1000), atol=1e-6)
        runs.append(res[on_grid])
    np.testing.assert_array_equal(runs[0]["time"], runs[1]["time"])
    residue = "residue" if fmi_version == "3" else "residue[1]"
    first = runs[0][residue][:, 0] if fmi_version == "3" else runs[0][residue]
    second = runs[1][residue][:, 0] if fmi_version == "3" else runs[1][residue]
    np.testing.assert_array_equal(first, second)
    assert np.abs(first).max() > 1.0                          # the step reached the output


# -- the variable table --------------------------------------------------------------------


def _edits(n_joints):
    def joints(k):
        return lambda text: text.replace(f"\nn_joints {n_joints}\n", f"\nn_joints {k}\n")

    def start_value(text):
        head, tail = text.split("\nstarts ", 1)
        count, first, rest = tail.split("\n", 2)
        return f"{head}\nstarts {count}\n{float(first) * 2 + 1!r}\n{rest}"

    out = {"one joint more": joints(n_joints + 1), "a start value": start_value}
    if n_joints > 1:
        out["one joint fewer"] = joints(n_joints - 1)
    return out


@pytest.mark.parametrize("n_joints", JOINTS)
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_a_variable_table_changed_after_the_build_is_refused(tmp_path, tmp_path_factory,
                                                             fmi_version, n_joints):
    path = built_fmu(tmp_path_factory, fmi_version, n_joints)
    untouched = _extract(path, tmp_path / "untouched")
    with FmuCoSimulation(path, unzipdir=untouched) as fmu:
        assert fmu.get("n_joints")[0] == n_joints
    for label, edit in _edits(n_joints).items():
        unzipdir = _extract(path, tmp_path / label.replace(" ", "_"))
        table = unzipdir / "resources" / "vcs_variables.txt"
        text = table.read_text()
        assert edit(text) != text, label
        table.write_text(edit(text))
        messages: list[tuple[int, str, str]] = []

        def log(status, cat, msg, messages=messages):
            messages.append((status, cat, msg))

        with pytest.raises(Exception):  # noqa: B017 - fmpy raises a bare Exception here
            FmuCoSimulation(path, unzipdir=unzipdir, log=log)
        errors = [m for s, c, m in messages if c == "logStatusError" and s >= 3]
        assert errors and "vcs_variables.txt" in errors[-1], (label, messages)


# -- what the tool says of itself ---------------------------------------------------------


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_generation_tool_names_the_package_version(tmp_path_factory, fmi_version):
    from importlib import metadata

    tool = _model_description(built_fmu(tmp_path_factory, fmi_version)).get("generationTool")
    assert tool.startswith(f"vcs-fmu {metadata.version('vcs-fmu')}")


@pytest.mark.parametrize("n_joints", JOINTS)
def test_build_fmu_counts_its_joints_in_words(tmp_path, capsys, n_joints):
    assert main(["build-fmu", "--joints", str(n_joints), "--out",
                 str(tmp_path / "s.fmu")]) == 0
    out = capsys.readouterr().out
    assert (f"{n_joints} joint," if n_joints == 1 else f"{n_joints} joints,") in out
    assert "1 joints" not in out
