"""System tests of the sensor FMU through fmpy (FMI 2.0 and 3.0).

``fmpy.simulate_fmu`` drives the FMU with input tables; it records the
outputs after each ``doStep``, so its row k + 1 (time (k + 1) dt) holds the
outputs of sample k of the Python reference (row 0 is the initial output).
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from support.fmu_traces import built_fmu, synthetic_trace

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import find_c_compiler
from vcs_fmu.fmu_instance import FmuCoSimulation
from vcs_fmu.signals import sensor_start_values

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
VERSIONS = ["2", "3"]


def input_table(trace, fmi_version):
    """The structured array fmpy.simulate_fmu takes as ``input``."""
    T, n = trace.measured_current.shape
    t = np.arange(T) * trace.dt
    if fmi_version == "3":
        sig = np.zeros(T, dtype=[("time", float), ("measured_current", float, (n,)),
                                 ("model_current", float, (n,)), ("adapt_request", bool)])
        sig["measured_current"] = trace.measured_current
        sig["model_current"] = trace.model_current
    else:
        cols = [("time", float)]
        cols += [(f"measured_current[{j + 1}]", float) for j in range(n)]
        cols += [(f"model_current[{j + 1}]", float) for j in range(n)]
        cols += [("adapt_request", bool)]
        sig = np.zeros(T, dtype=cols)
        for j in range(n):
            sig[f"measured_current[{j + 1}]"] = trace.measured_current[:, j]
            sig[f"model_current[{j + 1}]"] = trace.model_current[:, j]
    sig["time"] = t
    sig["adapt_request"] = trace.adapt_request
    return sig


def simulate(path, trace, fmi_version, start_values=None, outputs=("collision_any",)):
    return simulate_fmu(str(path), input=input_table(trace, fmi_version), output=list(outputs),
                        stop_time=trace.n_samples * trace.dt, output_interval=trace.dt,
                        start_values=start_values or {}, validate=True)


def first_detection_row(result):
    hits = np.flatnonzero(result["collision_any"])
    return None if hits.size == 0 else int(hits[0])


def fmpy_start_values(params, fmi_version):
    """SensorParams as fmpy start values (FMI 2: one entry per scalar)."""
    out = {}
    for name, value in sensor_start_values(params).items():
        if isinstance(value, list) and fmi_version == "2":
            out.update({f"{name}[{j + 1}]": v for j, v in enumerate(value)})
        elif isinstance(value, list):
            out[name] = np.array(value)
        else:
            out[name] = value
    return out


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_simulation_detects_the_collision_at_the_python_sample(tmp_path_factory, fmi_version):
    trace = synthetic_trace(duration_s=4.0, collision_time_s=3.1)
    ref = VirtualCollisionSensor(SensorParams()).run(trace.measured_current,
                                                     trace.model_current)
    k, joints = ref.first_detection()
    assert k is not None and k > trace.collision_sample
    res = simulate(built_fmu(tmp_path_factory, fmi_version), trace, fmi_version)
    assert first_detection_row(res) == k + 1
    assert np.isclose(res["time"][k + 1], (k + 1) * trace.dt)


@pytest.mark.slow
@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_simulation_of_a_drake_trace_detects_at_the_python_sample(tmp_path_factory,
                                                                  fmi_version):
    pytest.importorskip("pydrake")
    from support.fmu_traces import Trace

    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import build_testbed, run_testbed, sensor_params

    sc = load_scenario("scenarios/test_arm.toml")
    tb = build_testbed(sc, sensor_system=None)
    sig = run_testbed(tb).signals
    trace = Trace(dt=tb.dt, measured_current=np.asarray(sig["measured_current"]),
                  model_current=np.asarray(sig["model_current"]),
                  adapt_request=np.asarray(sig["adapt_request"]) > 0.5)
    params = sensor_params(sc, tb.n_joints, tb.dt, tb.reference.period_s)
    ref = VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
                                             trace.adapt_request)
    k, _ = ref.first_detection()
    assert k is not None
    path = built_fmu(tmp_path_factory, fmi_version, tb.n_joints)
    res = simulate(path, trace, fmi_version, fmpy_start_values(params, fmi_version),
                   outputs=("collision_any", "adapt_state"))
    assert first_detection_row(res) == k + 1
    np.testing.assert_array_equal(res["adapt_state"][1:], ref.adapt_state)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_parameters_set_as_start_values_change_the_behaviour(tmp_path_factory, fmi_version):
    path = built_fmu(tmp_path_factory, fmi_version)
    trace = synthetic_trace(duration_s=4.0, collision_time_s=3.1)
    base = simulate(path, trace, fmi_version)
    # a much higher sensitivity current: the same collision goes unnoticed (its current
    # grows at 60 A/s to the end of the trace: 54 A at 4 s)
    deaf = simulate(path, trace, fmi_version,
                    fmpy_start_values(SensorParams(coll_bias0=100.0), fmi_version))
    assert first_detection_row(base) is not None and first_detection_row(deaf) is None
    # a smaller one: detected earlier
    keen = simulate(path, trace, fmi_version,
                    fmpy_start_values(SensorParams(coll_bias0=0.4), fmi_version))
    assert first_detection_row(keen) < first_detection_row(base)
    # per-joint: only joint 2 (1-based) made deaf; the collision acts on joints 2 and 3
    p = SensorParams(coll_bias0=[1.0, 100.0, 1.0, 1.0, 1.0, 1.0])
    name = "collision[2]" if fmi_version == "2" else "collision"
    res = simulate(path, trace, fmi_version, fmpy_start_values(p, fmi_version),
                   outputs=("collision_any", name))
    col2 = res[name] if fmi_version == "2" else res[name][:, 1]
    assert not col2.any()
    # learning: with a short learning time the Set service applies within the trace
    trace.adapt_request[200:] = True
    short = SensorParams(learning_time_s=1.0, learning_stable_s=0.001)
    learn = simulate(path, trace, fmi_version, fmpy_start_values(short, fmi_version),
                     outputs=("collision_any", "adapt_state"))
    assert list(np.unique(learn["adapt_state"])) == [0, 1, 2, 3]
    # init at sample 200, learning from 201, 1000 learning samples: adapt at 1201 (a
    # reliability window of one sample)
    ref = VirtualCollisionSensor(short).run(
        trace.measured_current, trace.model_current, trace.adapt_request)
    assert np.flatnonzero(ref.adapt_state == 3)[0] == 1201
    np.testing.assert_array_equal(learn["adapt_state"][1:], ref.adapt_state)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_two_instances_in_one_process_stay_independent(tmp_path_factory, fmi_version):
    path = built_fmu(tmp_path_factory, fmi_version)
    hit = synthetic_trace(duration_s=1.5, collision_time_s=0.9, seed=2)
    quiet = synthetic_trace(duration_s=1.5, seed=7)
    with FmuCoSimulation(path, "alone") as alone:
        ref = []
        for k in range(hit.n_samples):
            alone.set("measured_current", hit.measured_current[k])
            alone.set("model_current", hit.model_current[k])
            alone.do_step(hit.dt)
            ref.append(alone.get("threshold"))
    with FmuCoSimulation(path, "a") as a, FmuCoSimulation(
            path, "b", start_values={"alpha": 1.5}) as b:
        for k in range(hit.n_samples):
            a.set("measured_current", hit.measured_current[k])
            a.set("model_current", hit.model_current[k])
            b.set("measured_current", quiet.measured_current[k])
            b.set("model_current", quiet.model_current[k])
            a.do_step(hit.dt)
            b.do_step(hit.dt)
            np.testing.assert_array_equal(a.get("threshold"), ref[k])
        assert a.get("alpha")[0] == 1.1 and b.get("alpha")[0] == 1.5


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_reset_and_reinstantiation_start_over(tmp_path_factory, fmi_version):
    path = built_fmu(tmp_path_factory, fmi_version)
    trace = synthetic_trace(duration_s=1.0, collision_time_s=0.6)

    def run(fmu):
        out = []
        for k in range(trace.n_samples):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.do_step(trace.dt, t=k * trace.dt)
            out.append(fmu.get("residue"))
        return np.array(out)

    with FmuCoSimulation(path) as fmu:
        first = run(fmu)
        fmu.reset()
        np.testing.assert_array_equal(run(fmu), first)
        fmu.reset(start_values={"filter_order": 4})
        assert fmu.get("filter_order")[0] == 4
        other = run(fmu)
        assert not np.array_equal(other, first)
        fmu.reset()                                  # back to the start values of the XML
        assert fmu.get("filter_order")[0] == 2
    with FmuCoSimulation(path) as again:
        np.testing.assert_array_equal(run(again), first)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_fmu_state_can_be_saved_and_restored(tmp_path_factory, fmi_version):
    path = built_fmu(tmp_path_factory, fmi_version)
    trace = synthetic_trace(duration_s=1.0, collision_time_s=0.7)
    with FmuCoSimulation(path) as fmu, FmuCoSimulation(path, "other") as other:
        for k in range(500):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.do_step(trace.dt)
        saved = fmu.get_state()

        def rest(f):
            out = []
            for k in range(500, trace.n_samples):
                f.set("measured_current", trace.measured_current[k])
                f.set("model_current", trace.model_current[k])
                f.do_step(trace.dt)
                out.append(np.concatenate([f.get("threshold"), f.get("collision")]))
            return np.array(out)

        a = rest(fmu)
        fmu.set_state(saved, time=0.5)
        b = rest(fmu)
        other.set_state(saved, time=0.5)            # into another instance
        c = rest(other)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
        with pytest.raises(FMICallException):
            other.set_state(saved[:-1])


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_nan_and_inf_inputs_assert_the_collision_with_a_warning(tmp_path_factory, fmi_version):
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version)) as fmu:
        fmu.set("measured_current", np.ones(6))
        fmu.set("model_current", np.ones(6))
        for _ in range(50):
            fmu.do_step(0.001)
        assert not fmu.get("collision").any()
        fmu.set("measured_current", [1, 1, np.nan, 1, 1, 1])
        fmu.set("model_current", [1, 1, 1, 1, np.inf, 1])
        fmu.do_step(0.001)                       # a warning status: no exception
        assert list(fmu.get("input_fault")) == [False, False, True, False, True, False]
        assert list(fmu.get("collision")) == [False, False, True, False, True, False]
        assert fmu.get("input_fault_any")[0] and fmu.get("collision_any")[0]
        warnings = [m for m in fmu.messages if m[0] == 1]
        assert len(warnings) == 2 and all(m[1] == "logStatusWarning" for m in warnings)
        assert "joint 3" in warnings[0][2] and "NaN" in warnings[0][2]
        fmu.set("measured_current", np.ones(6))
        fmu.set("model_current", np.ones(6))
        fmu.do_step(0.001)
        assert not fmu.get("input_fault").any() and not fmu.get("collision").any()


@pytest.mark.parametrize("fmi_version", VERSIONS)
@pytest.mark.parametrize(("name", "value", "shown"), [
    ("alpha", 0.9, "alpha"),
    ("filter_cutoff_hz", 700.0, "filter_cutoff_hz"),
    ("coll_bias0", [1, 1, 1, -1, 1, 1], "coll_bias0[4]"),
    ("us_buffer_len", 10**6, "us_buffer_len"),
])
def test_invalid_parameters_fail_initialization_naming_the_parameter(
        tmp_path_factory, fmi_version, name, value, shown):
    fmu = FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), start_values={name: value},
                          initialize=False)
    try:
        with pytest.raises(FMICallException):
            fmu.initialize()
        errors = [m for m in fmu.messages if m[0] >= 3]
        assert errors and f"invalid parameter {shown}" in errors[-1][2]
    finally:
        fmu._initialized = False
        fmu.free()


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_misuse_returns_an_error_status(tmp_path_factory, fmi_version):
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), initialize=False) as fmu:
        with pytest.raises(FMICallException):          # doStep before initialization
            fmu.do_step(0.001)
        with pytest.raises(FMICallException):          # outputs before initialization
            fmu.get("residue")
        fmu.initialize()
        with pytest.raises(FMICallException):          # an output cannot be set
            fmu.set("residue", np.zeros(6))
        with pytest.raises(FMICallException):          # fixed parameter after initialization
            fmu.set("alpha", 2.0)
        bad = fmu.variable("alpha")
        bad.vrs = [123456]                              # an unknown value reference
        with pytest.raises(FMICallException):
            fmu.get("alpha")
        assert "unknown value reference 123456" in fmu.messages[-1][2]
        fmu.do_step(0.001)                              # still usable


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_batched_access_reads_and_writes_as_get_and_set_and_raises_on_misuse(
        tmp_path_factory, fmi_version):
    """The batches a Drake system steps with call the library directly: values as
    ``get``/``set`` give, and a failed call raises as fmpy's own methods do."""
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), initialize=False) as fmu:
        outputs = fmu.batch(["residue", "collision", "joint_state"])
        with pytest.raises(FMICallException):          # outputs before initialization
            outputs.get_into(np.zeros(outputs.size))
        fmu.initialize()
        inputs = fmu.batch(["measured_current", "adapt_request"])
        inputs.set_from(np.r_[np.full(6, 3.0), 1.0])
        fmu.do_step(0.001)
        np.testing.assert_array_equal(fmu.get("measured_current"), np.full(6, 3.0))
        assert fmu.get("adapt_request")[0]
        got = outputs.get_into(np.zeros(outputs.size))
        np.testing.assert_array_equal(got, np.concatenate(
            [fmu.get("residue"), fmu.get("collision"), fmu.get("joint_state")]))
        with pytest.raises(FMICallException):          # an output cannot be set
            outputs.set_from(got)


@pytest.mark.parametrize("fmi_version", VERSIONS)
def test_events_are_logged_in_the_log_events_category(tmp_path_factory, fmi_version):
    trace = synthetic_trace(duration_s=4.0, collision_time_s=3.1)
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version), logging_on=True) as fmu:
        for k in range(trace.n_samples):
            fmu.set("measured_current", trace.measured_current[k])
            fmu.set("model_current", trace.model_current[k])
            fmu.do_step(trace.dt)
        events = [m for m in fmu.messages if m[1] == "logEvents"]
        assert any("collision" in m[2] for m in events)
    with FmuCoSimulation(built_fmu(tmp_path_factory, fmi_version)) as quiet:
        quiet.do_step(0.01)
        assert not [m for m in quiet.messages if m[1] == "logEvents"]
