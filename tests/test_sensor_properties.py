"""Properties of the sensor on parameter sets and inputs hypothesis draws (fixed seed):
the C core equals the reference, a saved and restored state continues as if never stopped,
a run in chunks equals one run, a NaN on one joint faults that joint only and it recovers,
and a zero residue never flags."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.ccore import CSensor

N = int(os.environ.get("VCS_FUZZ_EXAMPLES", "25"))
PROPS = settings(max_examples=N, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
BOOL_SIGNALS = ("collision", "joint_state", "input_fault", "envelope_collision")
FLOAT_SIGNALS = ("residue", "threshold", "model_error", "coll_bias")


@st.composite
def sensor_params(draw) -> SensorParams:
    n = draw(st.integers(1, 7))
    period = draw(st.sampled_from([0.0, 0.4, 0.7]))
    fields = dict(
        n_joints=n,
        dt=draw(st.sampled_from([0.001, 0.002, 0.0005])),
        filter_order=draw(st.integers(1, 5)),
        filter_cutoff_hz=draw(st.floats(3.0, 60.0)),
        noise_k=draw(st.floats(2.0, 6.0)),
        impulse_k=draw(st.floats(6.5, 20.0)),
        delta=draw(st.floats(0.0, 1.0)),
        us_buffer_len=draw(st.integers(5, 400)),
        alpha=draw(st.floats(1.0, 2.0)),
        coll_bias0=draw(st.lists(st.floats(0.05, 3.0), min_size=n, max_size=n)),
        tau_a_s=draw(st.floats(0.05, 50.0)),
        learning_time_s=draw(st.floats(0.05, 0.6)),
        learning_cycles=draw(st.integers(0, 2)) if period else 0,
        cycle_period_s=period,
        cycle_envelope=draw(st.booleans()),
        envelope_margin=draw(st.floats(0.05, 1.0)),
    )
    try:
        return SensorParams(**fields)
    except ValueError:
        reject()


@st.composite
def currents(draw, params: SensorParams):
    """(measured, model, request): a cyclic model current with ramps and holds, the
    measured one with a model error, noise and optional hits; a request at a random time."""
    n, dt = params.n_joints, params.dt
    T = draw(st.integers(200, 1500))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = np.arange(T) * dt
    period = params.cycle_period_s or 0.5
    phase = rng.uniform(0, 2 * np.pi, n)
    amp = rng.uniform(0.1, 3.0, n)
    model = amp * np.clip(1.5 * np.sin(2 * np.pi * t[:, None] / period + phase), -1, 1)
    measured = (model * rng.uniform(0.9, 1.1, n) + rng.uniform(-0.2, 0.2, n)
                + rng.normal(0.0, draw(st.floats(0.0, 0.1)), (T, n)))
    for _ in range(draw(st.integers(0, 3))):
        k, w, j = rng.integers(0, T), rng.integers(5, 200), rng.integers(0, n)
        measured[k:k + w, j] += rng.uniform(-4, 4)
    request = np.zeros(T, dtype=bool)
    if draw(st.booleans()):
        request[rng.integers(0, T // 2):] = True
    return measured, model, request


def _assert_traces_equal(a, b, exact: bool = True) -> None:
    for name in BOOL_SIGNALS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.adapt_state, b.adapt_state)
    for name in FLOAT_SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        if exact:
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-9, err_msg=name)


@st.composite
def cases(draw):
    params = draw(sensor_params())
    return params, draw(currents(params))


@PROPS
@given(case=cases())
def test_the_c_core_equals_the_reference_on_random_parameters_and_inputs(case):
    params, (meas, model, req) = case
    ref = VirtualCollisionSensor(params).run(meas, model, req)
    core = CSensor(params).run(meas, model, req)
    _assert_traces_equal(ref, core, exact=False)


@PROPS
@given(case=cases(), cut=st.floats(0.05, 0.95), c_core=st.booleans())
def test_a_restored_state_continues_as_if_never_stopped(case, cut, c_core):
    params, (meas, model, req) = case
    make = CSensor if c_core else VirtualCollisionSensor
    k = int(cut * len(meas))
    whole = make(params).run(meas, model, req)
    first = make(params)
    first.run(meas[:k], model[:k], req[:k])
    saved = first.get_state()
    first.run(meas[k:], model[k:], ~req[k:])           # the state moves on: not shared
    second = make(params)
    second.set_state(saved)
    rest = second.run(meas[k:], model[k:], req[k:])
    for name in (*BOOL_SIGNALS, *FLOAT_SIGNALS):
        np.testing.assert_array_equal(getattr(rest, name), getattr(whole, name)[k:],
                                      err_msg=name)


@PROPS
@given(case=cases(), cuts=st.lists(st.floats(0.0, 1.0), max_size=4), c_core=st.booleans())
def test_a_run_in_chunks_equals_one_run(case, cuts, c_core):
    params, (meas, model, req) = case
    make = CSensor if c_core else VirtualCollisionSensor
    whole = make(params).run(meas, model, req)
    edges = sorted({0, len(meas), *(int(c * len(meas)) for c in cuts)})
    sensor = make(params)
    parts = [sensor.run(meas[a:b], model[a:b], req[a:b])
             for a, b in zip(edges[:-1], edges[1:], strict=True)]
    for name in (*BOOL_SIGNALS, *FLOAT_SIGNALS):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]),
                                      getattr(whole, name), err_msg=name)


@PROPS
@given(case=cases(), where=st.floats(0.0, 0.99), joint=st.integers(0, 6),
       which=st.sampled_from(["measured", "model"]), bad=st.sampled_from([np.nan, np.inf]),
       c_core=st.booleans())
def test_a_bad_sample_on_one_joint_faults_that_joint_only_and_it_recovers(
        case, where, joint, which, bad, c_core):
    params, (meas, model, _req) = case
    make = CSensor if c_core else VirtualCollisionSensor
    j = joint % params.n_joints
    k = int(where * len(meas))
    clean = make(params).run(meas, model)
    meas_b, model_b = meas.copy(), model.copy()
    (meas_b if which == "measured" else model_b)[k, j] = bad
    hit = make(params).run(meas_b, model_b)
    fault = np.zeros_like(hit.input_fault)
    fault[k, j] = True
    np.testing.assert_array_equal(hit.input_fault, fault)
    assert hit.collision[k, j]                   # a sensor that cannot see stops the robot
    others = [i for i in range(params.n_joints) if i != j]
    for name in (*BOOL_SIGNALS, *FLOAT_SIGNALS):
        np.testing.assert_array_equal(getattr(hit, name)[:, others],
                                      getattr(clean, name)[:, others], err_msg=name)
    # the joint resumes: no fault after the sample, and the same as the clean run before it
    assert not hit.input_fault[k + 1:, j].any()
    np.testing.assert_array_equal(hit.residue[:k, j], clean.residue[:k, j])


@PROPS
@given(case=cases(), c_core=st.booleans())
def test_a_zero_residue_never_flags(case, c_core):
    params, (_meas, model, req) = case
    make = CSensor if c_core else VirtualCollisionSensor
    trace = make(params).run(model, model, req)
    assert not trace.collision.any()
    np.testing.assert_array_equal(trace.residue, 0.0)
