"""One output layout (vcs_fmu.signals): every copy of it, Python or C, agrees with it."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from support.fmu_traces import synthetic_trace

from vcs_fmu import SensorParams
from vcs_fmu.ccore import CSensor, find_c_compiler
from vcs_fmu.drake import CoreCollisionSensorSystem, VirtualCollisionSensorSystem
from vcs_fmu.sensor import SensorSample, SensorTrace
from vcs_fmu.signals import (
    FMU_OUTPUTS,
    INPUTS,
    OUTPUTS,
    PACKED_OUTPUTS,
    PER_JOINT_OUTPUTS,
    SCALAR_OUTPUTS,
    names,
    packed_size,
    packed_slices,
    unpack_signals,
)

ROOT = Path(__file__).resolve().parents[1]
CORE_H = (ROOT / "vcs_fmu" / "csrc" / "vcs_core.h").read_text()
CORE_C = "".join(p.read_text() for p in sorted((ROOT / "vcs_fmu" / "csrc").glob("*.c")))
MODEL_C = (ROOT / "fmu_build" / "csrc" / "vcs_model_variables.c").read_text()

#: C element type of a per-joint output in VcsJointOutput, by kind.
JOINT_C_TYPES = {"float": "double", "bool": "int32_t", "enum": "int32_t"}
#: C element type of a trace buffer in VcsTraceBuffers, by kind.
BUFFER_C_TYPES = {"float": "double", "bool": "uint8_t", "enum": "int8_t"}
#: Binding type of a variable in vcs_model_variables.c, by kind.
MODEL_C_TYPES = {"float": "VT_REAL", "bool": "VT_BOOL", "enum": "VT_ENUM"}


def _struct_fields(source: str, typedef: str) -> list[tuple[str, str]]:
    """(type, name) of the members of ``typedef struct { ... } typedef;``."""
    m = re.search(r"typedef struct \{([^}]*)\}\s*" + typedef + ";", source)
    assert m, f"{typedef} not found"
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    return re.findall(r"(\w+)\s*\*?\s*(\w+);", body)


def _function_body(source: str, name: str) -> str:
    m = re.search(name + r"\([^)]*\)\s*\{(.*?)\n\}", source, flags=re.S)
    assert m, f"{name} not found"
    return m.group(1)


def test_orders_follow_from_the_one_list_of_outputs():
    assert PER_JOINT_OUTPUTS + SCALAR_OUTPUTS == PACKED_OUTPUTS
    assert set(PACKED_OUTPUTS) == set(OUTPUTS)
    assert FMU_OUTPUTS[:len(OUTPUTS)] == OUTPUTS
    assert len(set(names(INPUTS + FMU_OUTPUTS))) == len(INPUTS + FMU_OUTPUTS)
    assert packed_size(4) == len(PER_JOINT_OUTPUTS) * 4 + len(SCALAR_OUTPUTS)
    where = packed_slices(4)
    assert [where[s.name].stop - where[s.name].start for s in PACKED_OUTPUTS] \
        == [s.size(4) for s in PACKED_OUTPUTS]
    assert where[PACKED_OUTPUTS[-1].name].stop == packed_size(4)


def test_sample_and_trace_fields_are_the_outputs_in_order():
    assert tuple(f.name for f in dataclasses.fields(SensorSample)) == names(OUTPUTS)
    assert tuple(f.name for f in dataclasses.fields(SensorTrace)) == ("time", *names(OUTPUTS))


def test_unpack_signals_inverts_the_packed_layout():
    n = 3
    data = np.arange(2 * packed_size(n), dtype=float).reshape(2, -1)
    out = unpack_signals(data, n)
    assert tuple(out) == names(PACKED_OUTPUTS)
    for name, sl in packed_slices(n).items():
        got = out[name] if out[name].ndim == 2 else out[name][:, None]
        np.testing.assert_array_equal(got, data[:, sl], err_msg=name)
    with pytest.raises(ValueError, match="signals"):
        unpack_signals(data[:, :-1], n)


def test_c_joint_output_struct_is_the_per_joint_outputs_in_order():
    fields = _struct_fields(CORE_H, "VcsJointOutput")
    assert fields == [(JOINT_C_TYPES[s.kind], s.name) for s in PER_JOINT_OUTPUTS]


def test_c_trace_buffers_are_the_outputs_in_order():
    fields = _struct_fields(CORE_H, "VcsTraceBuffers")
    assert fields == [(BUFFER_C_TYPES[s.kind], s.name) for s in OUTPUTS]


def test_c_packed_outputs_are_written_in_the_packed_layout():
    body = _function_body(CORE_C, "int vcs_sensor_outputs_packed")
    per_joint = re.findall(r"out\[(?:(\d+) \* n \+ |(n) \+ )?i\] = (?:\(double\))?jo->(\w+)",
                           body)
    assert tuple(name for _, _, name in per_joint) == names(PER_JOINT_OUTPUTS)
    blocks = [int(k) if k else (1 if one else 0) for k, one, _ in per_joint]
    assert blocks == list(range(len(PER_JOINT_OUTPUTS)))
    k = len(PER_JOINT_OUTPUTS)
    scalars = re.findall(r"out\[" + str(k) + r" \* n(?: \+ (\d+))?\] = (?:\(double\))?s->(\w+)",
                         body)
    assert tuple(name for _, name in scalars) == names(SCALAR_OUTPUTS)
    assert [int(k or 0) for k, _ in scalars] == list(range(len(SCALAR_OUTPUTS)))


def test_fmu_model_binds_every_output_with_its_type():
    table = re.search(r"JOINT_OUTPUTS\[\] = \{(.*?)\};", MODEL_C, flags=re.S).group(1)
    rows = re.findall(r'\{"(\w+)", (VT_\w+), offsetof\(VcsJointOutput, (\w+)\)\}', table)
    assert rows == [(s.name, MODEL_C_TYPES[s.kind], s.name) for s in PER_JOINT_OUTPUTS]
    bind = _function_body(MODEL_C, "int vcs_model_bind")
    for s in FMU_OUTPUTS:
        if not s.per_joint:
            m = re.search(r'strcmp\(v->base, "' + s.name + r'"\) == 0\) \{\s*b->type = (VT_\w+);'
                          r" b->kind = VK_OUTPUT;", bind)
            assert m and m.group(1) == MODEL_C_TYPES[s.kind], s.name
    for s in INPUTS:
        assert f'"{s.name}"' in bind, s.name


@pytest.mark.parametrize("system_class", [VirtualCollisionSensorSystem,
                                          CoreCollisionSensorSystem])
def test_drake_ports_are_the_layout_in_order_and_documented(system_class):
    if system_class is CoreCollisionSensorSystem and find_c_compiler() is None:
        pytest.skip("no C compiler")
    n = 2
    system = system_class(SensorParams(n_joints=n))
    ins = [(system.get_input_port(i).get_name(), system.get_input_port(i).size())
           for i in range(system.num_input_ports())]
    outs = [(system.get_output_port(i).get_name(), system.get_output_port(i).size())
            for i in range(system.num_output_ports())]
    assert ins == [(s.name, s.size(n)) for s in INPUTS]
    assert outs == [(s.name, s.size(n)) for s in PACKED_OUTPUTS] + [("signals", packed_size(n))]
    block = system_class.__doc__.split(".. pydrake_system::")[1].split("\n\n")[1]
    listed = re.findall(r"- (\w+)", block)
    assert listed == [name for name, _ in ins + outs]
    for name, _ in ins:
        assert getattr(system, f"get_{name}_input_port")().get_name() == name
    for name, _ in outs:
        assert getattr(system, f"get_{name}_output_port")().get_name() == name


@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler")
def test_c_packed_outputs_equal_the_sample_at_the_layout_slices():
    params = SensorParams(n_joints=3)
    trace = synthetic_trace(n_joints=3, duration_s=7.0, collision_time_s=5.0)
    core = CSensor(params)
    twin = CSensor(params)
    packed = np.zeros(packed_size(params.n_joints))
    where = packed_slices(params.n_joints)
    seen = False
    for k in range(trace.measured_current.shape[0]):
        meas = np.ascontiguousarray(trace.measured_current[k])
        model = np.ascontiguousarray(trace.model_current[k])
        core.step_packed(meas, model, False, packed)
        sample = twin.step(meas, model)
        if k % 89:
            continue
        for s in PACKED_OUTPUTS:
            np.testing.assert_array_equal(packed[where[s.name]],
                                          np.atleast_1d(getattr(sample, s.name)).astype(float),
                                          err_msg=s.name)
        seen |= sample.collision_any
    assert seen                 # flags compared set, not only clear
