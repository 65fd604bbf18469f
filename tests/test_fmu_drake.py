"""The FMU in Drake: the generic FmuSystem and the sensor FMU system."""

from __future__ import annotations

import numpy as np
import pytest
from support.fmu_traces import built_fmu, synthetic_trace

from vcs_fmu import SensorParams
from vcs_fmu.ccore import find_c_compiler

pytest.importorskip("pydrake")
pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import (  # noqa: E402
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial  # noqa: E402

from vcs_fmu.drake import FmuSystem, VirtualCollisionSensorSystem  # noqa: E402
from vcs_fmu.drake.fmu_sensor import SENSOR_OUTPUTS, FmuSensorSystem  # noqa: E402

LOGGED = ("residue", "threshold", "collision", "joint_state", "adapt_state", "collision_any",
          "signals")


def run_diagram(sensor, trace, request_time=None, twice=False):
    """Feed a trace to a sensor system; the logged outputs (T, size) by port name."""
    b = DiagramBuilder()
    b.AddSystem(sensor)
    t = np.arange(trace.n_samples) * trace.dt
    for name, data in (("measured_current", trace.measured_current),
                       ("model_current", trace.model_current)):
        src = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, data.T)))
        b.Connect(src.get_output_port(), sensor.GetInputPort(name))
    if request_time is None:
        req = b.AddSystem(ConstantVectorSource([0.0]))
    else:
        r = (t >= request_time).astype(float)[None, :]
        req = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, r)))
    b.Connect(req.get_output_port(), sensor.GetInputPort("adapt_request"))
    logs = {n: LogVectorOutput(sensor.GetOutputPort(n), b, trace.dt) for n in LOGGED}
    diagram = b.Build()
    sim = Simulator(diagram)
    end = (trace.n_samples - 1) * trace.dt
    sim.AdvanceTo(end)
    out = {n: lg.FindLog(sim.get_context()).data().T.copy() for n, lg in logs.items()}
    if twice:   # the same diagram again from a fresh context: the same result
        sim2 = Simulator(diagram, diagram.CreateDefaultContext())
        sim2.AdvanceTo(end)
        out2 = {n: lg.FindLog(sim2.get_context()).data().T.copy() for n, lg in logs.items()}
        return out, out2
    return out


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_sensor_fmu_system_equals_the_python_drake_system(tmp_path_factory, fmi_version):
    trace = synthetic_trace(duration_s=3.0, collision_time_s=2.2, adapt_request_time_s=0.3)
    params = SensorParams(learning_time_s=1.0, tau_a_s=1.0)
    py = run_diagram(VirtualCollisionSensorSystem(params), trace, request_time=0.3)
    fmu_sys = FmuSensorSystem(params, fmu_path=built_fmu(tmp_path_factory, fmi_version))
    fm = run_diagram(fmu_sys, trace, request_time=0.3)
    for name in LOGGED:
        np.testing.assert_array_equal(fm[name], py[name], err_msg=name)
    assert fm["collision_any"].any() and (fm["adapt_state"] == 3).any()


def test_sensor_fmu_system_has_the_ports_of_the_python_system(tmp_path_factory):
    params = SensorParams(n_joints=6)
    fmu_sys = FmuSensorSystem(params, fmu_path=built_fmu(tmp_path_factory, "2"))
    py = VirtualCollisionSensorSystem(params)

    def ports(s):
        ins = {s.get_input_port(i).get_name(): s.get_input_port(i).size()
               for i in range(s.num_input_ports())}
        outs = {s.get_output_port(i).get_name(): s.get_output_port(i).size()
                for i in range(s.num_output_ports())}
        return ins, outs

    assert ports(fmu_sys) == ports(py)
    assert set(SENSOR_OUTPUTS) | {"signals"} == set(ports(py)[1])


def test_sensor_fmu_system_is_an_fmu_system_with_the_python_systems_port_order(
        tmp_path_factory):
    params = SensorParams(n_joints=6)
    fmu_sys = FmuSensorSystem(params, fmu_path=built_fmu(tmp_path_factory, "2"))
    py = VirtualCollisionSensorSystem(params)
    assert isinstance(fmu_sys, FmuSystem) and fmu_sys.params is params
    assert fmu_sys.get_name() == "VirtualCollisionSensorFmu"

    def ordered(s):
        return ([s.get_input_port(i).get_name() for i in range(s.num_input_ports())],
                [s.get_output_port(i).get_name() for i in range(s.num_output_ports())])

    assert ordered(fmu_sys) == ordered(py)


def test_sensor_fmu_system_refuses_an_unknown_fmi_version():
    with pytest.raises(ValueError, match="fmi_version"):
        FmuSensorSystem(SensorParams(), fmi_version="4")


def test_context_holds_the_fmu_state_so_a_second_run_repeats_the_first(tmp_path_factory):
    trace = synthetic_trace(duration_s=1.5, collision_time_s=1.0)
    sys_ = FmuSensorSystem(SensorParams(), fmu_path=built_fmu(tmp_path_factory, "3"))
    first, second = run_diagram(sys_, trace, twice=True)
    for name in LOGGED:
        np.testing.assert_array_equal(first[name], second[name], err_msg=name)


def test_generic_fmu_system_with_chosen_ports_and_a_longer_period(tmp_path_factory):
    path = built_fmu(tmp_path_factory, "2")
    sys_ = FmuSystem(path, inputs=["measured_current", "model_current"],
                     outputs=["collision_any", "coll_bias"], period=0.005,
                     start_values={"coll_bias0": 2.0})
    assert sys_.num_input_ports() == 2 and sys_.get_output_port(1).size() == 6
    ctx = sys_.CreateDefaultContext()
    sys_.get_input_port(0).FixValue(ctx, np.ones(6))
    sys_.get_input_port(1).FixValue(ctx, np.ones(6))
    np.testing.assert_array_equal(sys_.get_output_port(1).Eval(ctx), 2.0 * np.ones(6))
    sim = Simulator(sys_, ctx)
    sim.AdvanceTo(0.1)
    assert sys_.get_output_port(0).Eval(ctx)[0] == 0.0
    assert sys_.get_fmu(ctx).time == pytest.approx(0.1)   # updates at 0, 0.005, ..., 0.095
    assert sys_.fmu.time == 0.0       # the default context's instance is never advanced
    assert sys_.get_fmu(sys_.CreateDefaultContext()) is sys_.fmu
    with pytest.raises(ValueError, match="not an input"):
        FmuSystem(path, inputs=["residue"], outputs=[], period=0.001)


@pytest.mark.slow
def test_vcs_simulate_with_the_fmu_gives_the_python_result(tmp_path):
    from drake_plant.simulate import simulate_scenario

    results = {}
    for sensor in ("python", "fmu"):
        result, _, _ = simulate_scenario("scenarios/test_arm.toml", sensor=sensor,
                                         out_dir=None, plots=False, write_trace=False)
        result = dict(result)
        result.pop("sensor")
        tb = dict(result.pop("testbed"))
        for key in ("wall_time_s", "sim_seconds_per_wall_second"):
            tb.pop(key, None)
        result["testbed"] = tb
        results[sensor] = result
    assert results["fmu"] == results["python"]
    assert results["python"]["collisions"][0]["detected"]


def _sensor_diagram(sensor, trace):
    """The sensor fed by zero-order-hold sources of a trace, its ``signals`` logged."""
    b = DiagramBuilder()
    b.AddSystem(sensor)
    t = np.arange(trace.n_samples) * trace.dt
    for name, data in (("measured_current", trace.measured_current),
                       ("model_current", trace.model_current)):
        src = b.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(t, data.T)))
        b.Connect(src.get_output_port(), sensor.GetInputPort(name))
    req = b.AddSystem(ConstantVectorSource([0.0]))
    b.Connect(req.get_output_port(), sensor.GetInputPort("adapt_request"))
    log = LogVectorOutput(sensor.GetOutputPort("signals"), b, trace.dt)
    return b.Build(), log


def test_plain_simulation_never_serialises_and_a_clone_resumes_where_it_was(tmp_path_factory):
    trace = synthetic_trace(duration_s=1.5, collision_time_s=1.0)
    sensor = FmuSensorSystem(SensorParams(), fmu_path=built_fmu(tmp_path_factory, "2"))
    diagram, _ = _sensor_diagram(sensor, trace)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.0005)                       # the update at t = 0
    assert sensor.snapshots_taken == 1          # the context's own instance, off the default
    sim.AdvanceTo(0.9)
    assert sensor.snapshots_taken == 1          # 900 steps, no serialisation, no copy
    clone = sim.get_context().Clone()
    end = (trace.n_samples - 1) * trace.dt
    sim.AdvanceTo(end)                          # the context leaves the state its clone holds
    assert sensor.snapshots_taken == 2          # ... so it took its own copy, once

    def signals(ctx):
        return sensor.GetOutputPort("signals").Eval(sensor.GetMyContextFromRoot(ctx)).copy()

    first = signals(sim.get_context())
    assert np.abs(first[:6]).max() > 0.1        # residues after the collision: not a start
    sim2 = Simulator(diagram, clone)
    sim2.AdvanceTo(end)
    assert sensor.snapshots_taken == 2          # the clone, alone with its instance: no copy
    np.testing.assert_array_equal(signals(clone), first)


@pytest.fixture(scope="module")
def fmu_run(tmp_path_factory):
    """The FMU sensor system's diagram, its logger, and the log of one uninterrupted run."""
    trace = synthetic_trace(duration_s=1.5, collision_time_s=1.0)
    sensor = FmuSensorSystem(SensorParams(), fmu_path=built_fmu(tmp_path_factory, "3"))
    diagram, log = _sensor_diagram(sensor, trace)
    end = (trace.n_samples - 1) * trace.dt
    sim = Simulator(diagram)
    sim.AdvanceTo(end)
    whole = log.FindLog(sim.get_context())
    assert whole.data()[:6].any()               # residues: the run is not all zeros
    return sensor, diagram, log, end, whole.sample_times().copy(), whole.data().copy()


def _assert_log_equals(log, context, times, data):
    np.testing.assert_array_equal(log.FindLog(context).sample_times(), times)
    np.testing.assert_array_equal(log.FindLog(context).data(), data)


def test_a_cloned_fmu_context_resumes_as_the_one_run(fmu_run):
    sensor, diagram, log, end, times, data = fmu_run
    sim = Simulator(diagram)
    sim.AdvanceTo(0.7005)      # between samples: the clone's simulator starts on no event
    clone = sim.get_context().Clone()
    sim.AdvanceTo(end)
    _assert_log_equals(log, sim.get_context(), times, data)
    Simulator(diagram, clone).AdvanceTo(end)       # its log holds 0 .. 0.7 s, then goes on
    _assert_log_equals(log, clone, times, data)


def test_two_simulators_interleaved_on_a_context_and_its_clone_give_the_one_run(fmu_run):
    """Each context advances its own FMU instance: stepping them in turn, in chunks,
    changes neither's outputs."""
    sensor, diagram, log, end, times, data = fmu_run
    sim_a = Simulator(diagram)
    sim_a.AdvanceTo(0.3005)
    sim_b = Simulator(diagram, sim_a.get_context().Clone())
    assert sensor.get_fmu(sensor.GetMyContextFromRoot(sim_b.get_context())) \
        is sensor.get_fmu(sensor.GetMyContextFromRoot(sim_a.get_context()))
    for t in np.arange(0.3505, end, 0.05):
        sim_a.AdvanceTo(t)
        sim_b.AdvanceTo(t - 0.02)
    sim_a.AdvanceTo(end)
    sim_b.AdvanceTo(end)
    assert sensor.get_fmu(sensor.GetMyContextFromRoot(sim_b.get_context())) \
        is not sensor.get_fmu(sensor.GetMyContextFromRoot(sim_a.get_context()))
    _assert_log_equals(log, sim_a.get_context(), times, data)
    _assert_log_equals(log, sim_b.get_context(), times, data)


def test_an_fmu_run_advanced_in_uneven_chunks_equals_one_run(fmu_run):
    """AdvanceTo in pieces that end between samples, on samples and right after one gives
    the outputs of one AdvanceTo, to the last bit."""
    sensor, diagram, log, end, times, data = fmu_run
    pieces = Simulator(diagram)
    for t in (0.0, 0.0005, 0.2, 0.2001, 0.4337, 0.9, 1.0005, end):
        pieces.AdvanceTo(t)
    _assert_log_equals(log, pieces.get_context(), times, data)


def test_a_dropped_clone_frees_its_fmu_instance(fmu_run):
    """The instance of a context is freed once nothing holds it (weakref.finalize)."""
    import gc
    import weakref

    sensor, diagram, log, end, times, data = fmu_run
    sim = Simulator(diagram)
    sim.AdvanceTo(0.01)
    clone = sim.get_context().Clone()
    sim.AdvanceTo(0.02)                  # the context takes a copy; the clone keeps the first
    fmu = weakref.ref(sensor.get_fmu(sensor.GetMyContextFromRoot(clone)).fmu)
    assert fmu() is not None
    del clone
    gc.collect()
    assert sensor.get_fmu(sensor.GetMyContextFromRoot(sim.get_context())).fmu is not None
    sim.AdvanceTo(0.03)                  # the context's own instance still steps
    assert fmu() is None
