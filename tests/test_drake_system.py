"""The sensor as a Drake LeafSystem: ports, declared state, equality with the reference."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.drake import CoreCollisionSensorSystem, VirtualCollisionSensorSystem
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision

PORTS_IN = ["measured_current", "model_current", "adapt_request", "supervision_scale",
            "acknowledge"]
PORTS_OUT = ["residue", "model_error", "coll_bias", "threshold", "threshold_ident", "collision",
             "collision_any", "joint_state", "adapt_state", "input_fault",
             "envelope_collision", "envelope_tested", "cannot_see", "envelope_standby",
             "envelope_armed", "signals"]


SYSTEMS = [VirtualCollisionSensorSystem, CoreCollisionSensorSystem]


def _diagram(trace, params, request_time, system=VirtualCollisionSensorSystem):
    """Sensor fed by zero-order-hold sources of a synthetic trace, outputs logged."""
    builder = DiagramBuilder()
    sensor = builder.AddSystem(system(params))
    t = trace.time
    for name, data in (("measured_current", trace.measured_current),
                       ("model_current", trace.model_current),
                       ("adapt_request", (t >= request_time).astype(float)[:, None])):
        # hold each sample over [t_k, t_k+1): the sensor samples at t_k exactly
        tt = np.append(t, t[-1] + params.dt)
        dd = np.vstack([data, data[-1:]]).T
        src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(tt, dd)))
        builder.Connect(src.get_output_port(), sensor.GetInputPort(name))
    logs = {name: LogVectorOutput(sensor.GetOutputPort(name), builder, params.dt)
            for name in ("residue", "threshold", "collision", "joint_state", "adapt_state")}
    return builder.Build(), logs


@pytest.fixture(scope="module")
def setup():
    params = SensorParams(learning_cycles=2, cycle_period_s=2.0)
    trace = inject_collision(cyclic_currents(cycles=4, seed=3), 6.4, joints=(2,))
    return params, trace


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_ports_are_named_as_in_the_design(system_class):
    system = system_class(SensorParams(n_joints=3))
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] \
        == PORTS_IN
    names = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert sorted(names) == sorted(PORTS_OUT)
    assert system.GetOutputPort("collision").size() == 3
    assert system.GetOutputPort("collision_any").size() == 1
    assert "pydrake_system" in system_class.__doc__


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_simulating_twice_from_the_same_context_gives_identical_outputs(setup, system_class):
    params, trace = setup
    diagram, logs = _diagram(trace, params, 0.5, system_class)
    sim = Simulator(diagram)
    context = sim.get_mutable_context()
    initial = context.Clone()
    sim.AdvanceTo(7.0)
    first = {k: log.FindLog(context).data().copy() for k, log in logs.items()}
    context.SetTimeStateAndParametersFrom(initial)
    for log in logs.values():
        log.FindMutableLog(context).Clear()
    sim.Initialize()
    sim.AdvanceTo(7.0)
    for k, log in logs.items():
        np.testing.assert_array_equal(log.FindLog(context).data(), first[k], err_msg=k)
    assert first["collision"].any()     # the injected collision was seen


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_drake_system_equals_the_reference_sensor(setup, system_class):
    params, trace = setup
    diagram, logs = _diagram(trace, params, 0.5, system_class)
    sim = Simulator(diagram)
    sim.AdvanceTo(7.0)
    context = sim.get_context()
    ref = VirtualCollisionSensor(params).run(trace.measured_current[:7001],
                                             trace.model_current[:7001],
                                             trace.time[:7001] >= 0.5)
    # The logger samples at t_k before the update at t_k: its sample k holds
    # the outputs of the update at t_(k-1), i.e. reference sample k - 1.
    times = logs["residue"].FindLog(context).sample_times()
    k = np.round(times / params.dt).astype(int)[1:] - 1
    assert k.size > 6000

    def logged(name):
        return logs[name].FindLog(context).data().T[1:]

    np.testing.assert_allclose(logged("residue"), ref.residue[k], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(logged("collision") > 0.5, ref.collision[k])
    np.testing.assert_array_equal(logged("joint_state"), ref.joint_state[k])
    np.testing.assert_array_equal(logged("adapt_state")[:, 0], ref.adapt_state[k])


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_packed_signals_port_equals_the_individual_ports(setup, system_class):
    from vcs_fmu.drake import unpack_signals
    from vcs_fmu.signals import PER_JOINT_OUTPUTS, names

    params, trace = setup
    diagram, logs = _diagram(trace, params, 0.5, system_class)
    sensor = next(s for s in diagram.GetSystems() if isinstance(s, system_class))
    sim = Simulator(diagram)
    sim.AdvanceTo(6.6)            # past the injected collision at 6.4 s
    context = sensor.GetMyContextFromRoot(sim.get_context())
    packed = unpack_signals(sensor.GetOutputPort("signals").Eval(context)[None, :],
                            params.n_joints)
    for name in names(PER_JOINT_OUTPUTS):
        np.testing.assert_array_equal(packed[name][0],
                                      sensor.GetOutputPort(name).Eval(context), err_msg=name)
    for name in ("collision_any", "adapt_state"):
        assert packed[name][0] == sensor.GetOutputPort(name).Eval(context)[0]
    assert packed["residue"][0].any()         # a real sample, not the defaults


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_a_cloned_context_keeps_its_own_sensor_state(setup, system_class):
    """Two contexts advanced in turn: the C engine must reload each one's own
    state; the Python system must not change a clone's state in place."""
    params, trace = setup
    diagram, logs = _diagram(trace, params, 0.5, system_class)
    sim_a = Simulator(diagram)
    sim_a.AdvanceTo(3.0)
    sim_b = Simulator(diagram, sim_a.get_context().Clone())
    sensor = next(s for s in diagram.GetSystems() if isinstance(s, system_class))
    if system_class is VirtualCollisionSensorSystem:
        before = sensor.get_sensor_state(sensor.GetMyContextFromRoot(sim_b.get_context())).k
        sim_a.AdvanceTo(3.5)
        after = sensor.get_sensor_state(sensor.GetMyContextFromRoot(sim_b.get_context())).k
        assert after == before
    sim_a.AdvanceTo(6.6)          # the engine now holds context a's state
    sim_b.AdvanceTo(6.6)          # must first restore b's (at 3 s)
    ctx_a, ctx_b = sim_a.get_context(), sim_b.get_context()
    np.testing.assert_array_equal(logs["threshold"].FindLog(ctx_b).data()[:, -1],
                                  logs["threshold"].FindLog(ctx_a).data()[:, -1])


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_a_run_advanced_in_uneven_chunks_equals_one_run(setup, system_class):
    """AdvanceTo in pieces that end between samples, on samples and right after one gives
    the outputs of one AdvanceTo, to the last bit."""
    params, trace = setup
    diagram, logs = _diagram(trace, params, 0.5, system_class)
    whole = Simulator(diagram)
    whole.AdvanceTo(7.0)
    pieces = Simulator(diagram)
    for t in (0.0, 0.0005, 1.0, 1.0001, 2.3337, 4.0, 6.4005, 7.0):
        pieces.AdvanceTo(t)
    for k, log in logs.items():
        np.testing.assert_array_equal(log.FindLog(pieces.get_context()).data(),
                                      log.FindLog(whole.get_context()).data(), err_msg=k)


def test_the_c_system_never_copies_its_core_in_the_loop_of_one_context(monkeypatch):
    """With the cycle envelope on (a core state of more than a megabyte), a simulation of
    one context makes one core instance of its own at its first update and none after
    it; a clone of the context makes the next update copy the core, once, and the clone
    keeps the state it had."""
    from vcs_fmu.drake import systems as vdrake

    copies = []
    original = vdrake._CoreState.copy

    def counted(self):
        copies.append(self)
        return original(self)

    monkeypatch.setattr(vdrake._CoreState, "copy", counted)
    params = SensorParams(n_joints=2, cycle_envelope=True)
    system = CoreCollisionSensorSystem(params)
    sim = Simulator(system)
    context = sim.get_mutable_context()
    system.get_measured_current_input_port().FixValue(context, [1.0, 2.0])
    system.get_model_current_input_port().FixValue(context, [1.0, 1.5])
    sim.AdvanceTo(0.5 * params.dt)
    assert len(copies) == 1         # off the system's model value, once
    sim.AdvanceTo(300.5 * params.dt)
    assert len(copies) == 1
    assert system.get_core(context).sample_count == 301
    kept = context.Clone()
    sim.AdvanceTo(310.5 * params.dt)
    assert len(copies) == 2
    assert system.get_core(kept).sample_count == 301
    assert system.get_core(context).sample_count == 311


@pytest.mark.parametrize("system_class", SYSTEMS)
def test_two_contexts_stepped_in_turn_each_see_their_own_inputs(setup, system_class):
    """Two independent contexts of one system, advanced sample by sample in turn, one fed
    a collision the other is not: each gives what it gives alone (no step buffer or
    other mutable data is shared through the system)."""
    params, trace = setup
    calm = cyclic_currents(cycles=4, seed=3)
    builder = DiagramBuilder()
    sensor = builder.AddSystem(system_class(params))
    diagram = builder.Build()

    def run(sources):
        sims = [Simulator(diagram, diagram.CreateDefaultContext()) for _ in sources]
        flags = [[] for _ in sources]
        for k in range(int(7.0 / params.dt)):
            for sim, tr, out in zip(sims, sources, flags, strict=True):
                ctx = sensor.GetMyContextFromRoot(sim.get_context())
                sensor.GetInputPort("measured_current").FixValue(ctx, tr.measured_current[k])
                sensor.GetInputPort("model_current").FixValue(ctx, tr.model_current[k])
                sensor.GetInputPort("adapt_request").FixValue(ctx, [float(k >= 500)])
                sim.AdvanceTo(k * params.dt)
                out.append(sensor.GetOutputPort("collision").Eval(ctx).copy())
        return [np.array(f) for f in flags]

    buffers = [name for name, value in vars(sensor).items()
                if isinstance(value, np.ndarray) and value.flags.writeable]
    assert not buffers, f"mutable arrays held by the system: {buffers}"
    (alone,) = run([trace])
    hit, quiet = run([trace, calm])
    (quiet_alone,) = run([calm])
    assert alone.any() and not quiet_alone.any()
    np.testing.assert_array_equal(hit, alone)
    np.testing.assert_array_equal(quiet, quiet_alone)
