"""Back-to-back: the Python reference against the C core and the FMU (FMI 2 and 3).

On the same traces, every implementation must give the same collision flags,
joint states and adaptation states at every sample, and float outputs equal
to within 1e-9 (in practice they are bit-identical: the C core performs the
same operations in the same order).

The FMU is stepped one sample per ``doStep`` through fmpy; fmpy records the
outputs after each step, so FMU step k holds sample k of the reference.
"""

from __future__ import annotations

import numpy as np
import pytest
from support.fmu_traces import built_fmu, program_trace, run_fmu_per_sample, synthetic_trace

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.params import PAPER_SENSOR

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")

FLOATS = ("residue", "model_error", "coll_bias", "threshold", "threshold_ident")
EXACT = ("collision", "joint_state", "input_fault", "collision_any", "adapt_state",
         "envelope_collision", "envelope_tested", "envelope_standby", "envelope_armed")
TOL = 1e-9

CASES = {
    "collision": (dict(duration_s=4.0, collision_time_s=3.1), {}),
    "adaptation_and_faults": (
        dict(duration_s=6.0, adapt_request_time_s=0.4, collision_time_s=5.6, seed=1,
             nan_samples=(50, 51, 2500)),
        dict(learning_time_s=3.0, tau_a_s=1.5)),
    # the parameters of issue 10 away from their defaults, set as FMU start values
    "issue10_parameters": (
        dict(duration_s=4.0, adapt_request_time_s=0.3, collision_time_s=3.5, seed=4),
        dict(learning_time_s=1.0, learning_stable_s=0.3, learning_growth_tol=0.2,
             steady_entry_ratio=0.8, unsafe_min_dwell_s=0.005, noise_bias_k=20.0)),
    "other_filter_and_buffer": (
        dict(duration_s=3.2, seed=3, noise_a=0.05, collision_time_s=2.85),
        dict(filter_order=5, filter_cutoff_hz=12.0, us_buffer_len=37, delta=0.2,
             ts_steady_s=0.05)),
}
# The cycle envelope (issue 14): learning, fold, tracking through random waits, a held
# collision it flags in mid-move and input faults while armed; and a changed program
# that makes it stand down. Short bins and a short adaptation time constant, so the
# slow adaptation of the band changes values within the trace.
ENVELOPE = dict(cycle_envelope=True, learning_time_s=4.5, envelope_bin_s=0.007,
                envelope_tau_s=0.05)
CASES.update({
    "envelope_collision_and_faults": (
        ("program", dict(collision_after_s=8.0, nan_samples=(5330, 5331))), ENVELOPE),
    "envelope_program_change": (
        ("program", dict(changed_program_seed=7, change_after_cycles=5)), ENVELOPE),
    # an offset that appears in a dwell (taken in there) and a false alarm that recurs
    # at the same point of every cycle (taught to the band)
    "envelope_dwell_offset_and_recurrence": (
        ("program", dict(cycles=14, dwell_s=0.3, bump_from_cycle=8,
                         dwell_offset_after_s=6.0)), ENVELOPE),
    # acknowledged false alarms: the envelope's (a bump) and the paper's (in a dwell)
    "envelope_acknowledge": (
        ("program", dict(cycles=12, dwell_s=0.3, bump_from_cycle=7,
                         acknowledge_at_s=(16.0, 20.5))), {**ENVELOPE, "recurrence_cycles": 50}),
    # the paper's sensor exactly as published (the preset "paper"), and the default one
    "paper_adaptation_and_faults": (CASES["adaptation_and_faults"][0],
                                    {**PAPER_SENSOR, **CASES["adaptation_and_faults"][1]}),
    "paper_collision": (CASES["collision"][0], PAPER_SENSOR),
    # a held contact in a dwell flagged by the paper's test, then acknowledged: before any
    # adaptation (Coll_bias raised) and after the Set service (Coll_Ident applied at once)
    "paper_flag_acknowledged": (
        dict(duration_s=3.0, collision_time_s=1.0, collision_peak_a=1.5,
             acknowledge_at_s=(1.5,)), PAPER_SENSOR),
    "adaptive_flag_acknowledged": (
        dict(duration_s=5.0, adapt_request_time_s=0.3, collision_time_s=3.0,
             collision_peak_a=1.5, acknowledge_at_s=(3.5,)),
        dict(learning_time_s=1.0, tau_a_s=1.5)),
    "default_program_collision": (("program", dict(collision_after_s=12.0, cycles=10)), {}),
})


def make_trace(tkw):
    if isinstance(tkw, tuple):
        return program_trace(**tkw[1])
    return synthetic_trace(**tkw)


def assert_same(ref, other, label):
    for name in FLOATS:
        a, b = np.asarray(getattr(ref, name)), np.asarray(other[name])
        assert a.shape == b.shape, (label, name)
        both_nan = np.isnan(a) & np.isnan(b)
        diff = np.where(both_nan, 0.0, np.abs(a - b))
        assert np.max(diff) <= TOL, (label, name, float(np.max(diff)))
    for name in EXACT:
        a = np.asarray(getattr(ref, name)).astype(np.int64)
        b = np.asarray(other[name]).astype(np.int64)
        mismatch = np.flatnonzero((a != b).reshape(a.shape[0], -1).any(axis=1))
        assert mismatch.size == 0, (label, name, mismatch[:5])


def reference(trace, params):
    return VirtualCollisionSensor(params).run(trace.measured_current, trace.model_current,
                                              trace.adapt_request,
                                              acknowledge=trace.acknowledge)


@pytest.mark.parametrize("case", sorted(CASES))
def test_c_core_equals_python(case):
    tkw, pkw = CASES[case]
    trace = make_trace(tkw)
    params = SensorParams(**pkw)
    ref = reference(trace, params)
    c = CSensor(params).run(trace.measured_current, trace.model_current, trace.adapt_request,
                            acknowledge=trace.acknowledge)
    assert_same(ref, c.as_dict(), f"C {case}")
    if trace.collision_sample is not None:
        assert ref.first_detection()[0] is not None   # the trace exercises detection
    if pkw.get("cycle_envelope"):                      # ... and the envelope
        assert ref.envelope_collision.any() or ref.envelope_standby.any()


def _c_envelope_arrays(state: bytes, n: int, used: int, n_segments: int) -> dict:
    """The envelope's arrays at the end of a C core state (vcs_sensor_state_get): per
    joint yp, dp, vlo, vhi, off, wlo, whi; per bin and joint rlo, rhi, lo, hi; per
    segment seg_first, seg_nb; per bin rep."""
    seg = (2 * n_segments + used) * 4
    start = len(state) - seg - (7 * n + 4 * used * n) * 8
    body = np.frombuffer(state[start:len(state) - seg], dtype=np.float64)
    out = {"rep": np.frombuffer(state[len(state) - used * 4:], dtype=np.int32)}
    for k, name in enumerate(("yp", "dp", "vlo", "vhi", "off", "wlo", "whi")):
        out[name] = body[k * n:(k + 1) * n]
    rest = body[7 * n:]
    for k, name in enumerate(("rlo", "rhi", "lo", "hi")):
        out[name] = rest[k * used * n:(k + 1) * used * n]
    return out


@pytest.mark.parametrize("tau_s", [0.05, 0.004], ids=["tau 50 ms", "tau below a bin"])
@pytest.mark.parametrize("case", sorted(c for c in CASES if c.startswith("envelope")))
def test_the_c_core_learns_and_adapts_the_same_envelope(case, tau_s):
    """The envelope's state itself, not only the flags it gives: after the trace (and
    half-way through it) the learned ranges and bands of every bin, the range of R over
    the visit in progress and the program clock's last I_DM,f and its derivative are bit
    for bit those of the Python reference (a band that adapts differently may flag the
    same samples on a short trace). ``tau below a bin`` runs the step of a visit capped
    at 1."""
    tkw, pkw = CASES[case]
    trace = make_trace(tkw)
    params = SensorParams(**{**pkw, "envelope_tau_s": tau_s})
    half = trace.n_samples // 2 + 1234
    for end in (half, trace.n_samples):
        py = VirtualCollisionSensor(params)
        c = CSensor(params)
        args = (trace.measured_current[:end], trace.model_current[:end],
                trace.adapt_request[:end])
        ack = None if trace.acknowledge is None else trace.acknowledge[:end]
        py.run(*args, acknowledge=ack)
        c.run(*args, acknowledge=ack)
        E = py._state.envelope
        assert E.mode == c.envelope_mode
        g = E.n_seg if E.n_seg > 0 else E.n_occ
        arrays = _c_envelope_arrays(c.get_state(), E.n, E.used, g)
        used = E.used * E.n
        assert used > 0
        for name in ("rlo", "rhi", "lo", "hi"):
            np.testing.assert_array_equal(arrays[name], np.asarray(getattr(E, name)[:used]),
                                          err_msg=f"{case} {name} at {end}")
        for name in ("vlo", "vhi", "yp", "dp", "off", "wlo", "whi"):
            np.testing.assert_array_equal(arrays[name], np.asarray(getattr(E, name)),
                                          err_msg=f"{case} {name} at {end}")
        np.testing.assert_array_equal(arrays["rep"], np.asarray(E.rep[:E.used]),
                                      err_msg=f"{case} rep at {end}")


@pytest.mark.parametrize("fmi_version", ["2", "3"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_fmu_equals_python_sample_by_sample(tmp_path_factory, fmi_version, case):
    from vcs_fmu.fmu_instance import FmuCoSimulation
    from vcs_fmu.signals import sensor_start_values

    tkw, pkw = CASES[case]
    trace = make_trace(tkw)
    params = SensorParams(**pkw)
    ref = reference(trace, params)
    path = built_fmu(tmp_path_factory, fmi_version)
    with FmuCoSimulation(path, start_values=sensor_start_values(params)) as fmu:
        out = run_fmu_per_sample(fmu, trace)
    assert_same(ref, out, f"FMI {fmi_version} {case}")


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmu_long_steps_hold_the_inputs_and_run_every_sample(tmp_path_factory, fmi_version):
    from vcs_fmu.fmu_instance import FmuCoSimulation

    trace = synthetic_trace(duration_s=2.0, collision_time_s=1.5)
    m = 5                                       # samples per communication step
    held_meas = np.repeat(trace.measured_current[::m], m, axis=0)
    held_model = np.repeat(trace.model_current[::m], m, axis=0)
    ref = VirtualCollisionSensor(SensorParams()).run(held_meas, held_model)
    path = built_fmu(tmp_path_factory, fmi_version)
    with FmuCoSimulation(path) as fmu:
        for s in range(trace.n_samples // m):
            fmu.set("measured_current", trace.measured_current[s * m])
            fmu.set("model_current", trace.model_current[s * m])
            fmu.do_step(m * trace.dt)
            k = s * m + m - 1                   # the last sample of the step
            np.testing.assert_array_equal(fmu.get("residue"), ref.residue[k])
            np.testing.assert_array_equal(fmu.get("collision"), ref.collision[k])
            np.testing.assert_array_equal(fmu.get("joint_state"), ref.joint_state[k])


@pytest.fixture(scope="module")
def drake_trace():
    """Currents of the 4-axis testbed arm hitting a cardboard box after learning."""
    pytest.importorskip("pydrake")
    from support.fmu_traces import Trace

    from drake_plant.scenario import load_scenario
    from drake_plant.testbed import build_testbed, run_testbed, sensor_params

    sc = load_scenario("scenarios/test_arm.toml")
    tb = build_testbed(sc, sensor_system=None)
    res = run_testbed(tb)
    sig = res.signals
    trace = Trace(dt=tb.dt, measured_current=np.asarray(sig["measured_current"]),
                  model_current=np.asarray(sig["model_current"]),
                  adapt_request=np.asarray(sig["adapt_request"]) > 0.5)
    return trace, sensor_params(sc, tb.n_joints, tb.dt, tb.reference.period_s)


@pytest.mark.slow
@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_fmu_and_c_equal_python_on_a_drake_trace(tmp_path_factory, drake_trace, fmi_version):
    from vcs_fmu.fmu_instance import FmuCoSimulation
    from vcs_fmu.signals import sensor_start_values

    trace, params = drake_trace
    ref = reference(trace, params)
    assert ref.first_detection()[0] is not None
    assert (ref.adapt_state == 3).any()            # the learned sensitivity was set
    c = CSensor(params).run(trace.measured_current, trace.model_current, trace.adapt_request)
    assert_same(ref, c.as_dict(), "C drake")
    path = built_fmu(tmp_path_factory, fmi_version, params.n_joints)
    with FmuCoSimulation(path, start_values=sensor_start_values(params)) as fmu:
        out = run_fmu_per_sample(fmu, trace)
    assert_same(ref, out, f"FMI {fmi_version} drake")


def test_c_core_equals_python_on_a_minute_of_the_work_cell_soak():
    """The soak of ``test_soak.py`` runs on the C core; here the two agree on its first
    minute: unsafe states, the Set wait, the noise floor of Coll_bias and a collision."""
    from vcs_fmu.testing.synthetic import inject_collision, work_cell_currents

    trace = work_cell_currents(duration_s=60.0, seed=7)
    hit = inject_collision(trace, float(trace.move_starts_s[4, 3]) + 0.4, joints=(1, 2),
                           rise_a_per_s=30.0, peak_a=2.0)
    params = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=trace.cycle_period_s)
    req = np.zeros(len(trace.time), dtype=bool)
    req[5:] = True
    ref_sensor = VirtualCollisionSensor(params)
    ref = ref_sensor.run(hit.measured_current, hit.model_current, req)
    c_sensor = CSensor(params)
    c = c_sensor.run(hit.measured_current, hit.model_current, req)
    assert_same(ref, c.as_dict(), "C work cell")
    assert c_sensor.set_record == ref_sensor.set_record
    assert ref.first_detection()[0] is not None and ref_sensor.set_time is not None
    assert np.any(ref.joint_state >= 2)                  # the unsafe states were visited
