"""The sensor's inputs and outputs, defined once: names, sizes, types, order.

Everything that lists the sensor's signals derives from the tuples here: the
fields of :class:`vcs_fmu.sensor.SensorSample` and ``SensorTrace`` (checked
by a test), the ports of the Drake sensor systems and the packed ``signals``
vector (:mod:`vcs_fmu.drake`), the ctypes structures of the C core binding
(:mod:`vcs_fmu.ccore`), the FMU's variables (:mod:`fmu_build.variables`).
The C tables that repeat the order (``VcsJointOutput``, ``VcsTraceBuffers``
and ``vcs_sensor_outputs_packed`` in ``vcs_core``, ``JOINT_OUTPUTS`` in
``vcs_model_variables.c``) are checked against it by ``tests/test_signals.py``.

Orders
------
:data:`OUTPUTS`
    That of a sample and a trace (and of the C trace buffers).
:data:`PACKED_OUTPUTS`
    The per-joint outputs (blocks of n, in the order of :data:`OUTPUTS`),
    then the scalar ones: the layout of the ``signals`` port (11 n + 4
    values), of the C core's packed outputs, and the order of the Drake
    systems' output ports.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "FLOAT_SIGNALS",
    "FMU_OUTPUTS",
    "INPUTS",
    "OUTPUTS",
    "PACKED_OUTPUTS",
    "PER_JOINT_OUTPUTS",
    "SCALAR_OUTPUTS",
    "Signal",
    "TRACE_DTYPES",
    "names",
    "packed_size",
    "packed_slices",
    "sensor_start_values",
    "unpack_signals",
]


@dataclasses.dataclass(frozen=True)
class Signal:
    """One input or output of the sensor.

    Attributes
    ----------
    name : the name of the port, the field and the FMU variable.
    per_joint : one value per joint (size n), else a scalar (size 1).
    kind : "float" (in ``unit``), "bool" (0 / 1) or "enum" (integer codes).
    unit : "A", "1" for a dimensionless factor, or "" for flags and codes.
    description : one line, as in the model description.
    enum : for ``kind == "enum"``, the name of the enumeration
        (:class:`vcs_fmu.sensor.JointState` or ``AdaptState``).
    default : for an input, its value when nothing drives it (the FMU's start
        value, an unconnected Drake port).
    """

    name: str
    per_joint: bool
    kind: str
    unit: str
    description: str
    enum: str | None = None
    default: float = 0.0

    def size(self, n_joints: int) -> int:
        """Number of values for ``n_joints`` joints."""
        return n_joints if self.per_joint else 1


#: The sensor's inputs, in the order of its input ports.
INPUTS = (
    Signal("measured_current", True, "float", "A",
           "I_i: motor current measured by the drive's current sensor"),
    Signal("model_current", True, "float", "A",
           "I_DM,i: current predicted by the controller's internal dynamic model (eq. 2)"),
    Signal("adapt_request", False, "bool", "",
           "AdaptReq: its rising edge starts Init, Learning, Set and Adapt (Section 4)"),
    Signal("supervision_scale", False, "float", "1",
           "beyond the paper: 1 normal supervision; above 1 less sensitive (both tests'"
           " thresholds times it), 0 muted (intended contact); learns nothing unless 1",
           default=1.0),
    Signal("acknowledge", False, "bool", "",
           "beyond the paper: its rising edge after a stop says the latest flagged episode"
           " was no collision; it teaches the test that flagged it, where it flagged"),
)

#: The sensor's outputs, in the order of a sample and a trace.
OUTPUTS = (
    Signal("residue", True, "float", "A", "R_i = I_i - I_DM,i, both low-pass filtered (eq. 1)"),
    Signal("model_error", True, "float", "A", "m_err,i: model error estimate (eqs. 7-11)"),
    Signal("coll_bias", True, "float", "A",
           "Coll_bias,i: sensitivity, current of the smallest collision to detect (eq. 14)"),
    Signal("threshold", True, "float", "A",
           "S_coll,i = alpha (m_err,i + Coll_bias,i) (eqs. 4, 17)"),
    Signal("threshold_ident", True, "float", "A",
           "S_Ident,i = m_err,i + Coll_Ident,i of the bias estimation block (eq. 12)"),
    Signal("collision", True, "bool", "",
           "Collision_i: |R_i| > S_coll,i outside the moving state (eq. 3), or an input fault"),
    Signal("collision_any", False, "bool", "", "a collision on any joint"),
    Signal("joint_state", True, "enum", "", "state of the motion FSM (Figure 6)",
           enum="JointState"),
    Signal("adapt_state", False, "enum", "", "state of the sensitivity FSM (Figure 10)",
           enum="AdaptState"),
    Signal("input_fault", True, "bool", "",
           "a NaN or infinite current on this joint in the last sample (collision asserted)"),
    # beyond the paper: the cycle envelope (SensorParams.cycle_envelope, vcs_fmu.envelope)
    Signal("envelope_collision", True, "bool", "",
           "beyond the paper: the cycle envelope's test fired (R outside the band learned at"
           " this point of the program, in any state); included in collision"),
    Signal("envelope_tested", True, "bool", "",
           "beyond the paper: the cycle envelope's test ran on this joint (armed, a learned"
           " band here, not left to the paper's test while the program is still)"),
    Signal("envelope_standby", False, "bool", "",
           "beyond the paper: the cycle envelope stands down (the model current no longer"
           " matches the learned program) until it has re-learned the program"),
    Signal("envelope_armed", False, "bool", "",
           "beyond the paper: the cycle envelope is armed (it follows the learned program)"),
    Signal("cannot_see", True, "bool", "",
           "beyond the paper: the sensor cannot see on this joint: measured and model"
           " currents of another scale (units, gear ratio), or a learned sensitivity large"
           " against the currents"),
)

#: The outputs of the FMU: those of the sensor, then one FMU-only flag.
FMU_OUTPUTS = OUTPUTS + (
    Signal("input_fault_any", False, "bool", "", "an input fault on any joint"),
)

#: Per-joint outputs, in the order of :data:`OUTPUTS` (that of ``SensorState.last``).
PER_JOINT_OUTPUTS = tuple(s for s in OUTPUTS if s.per_joint)
#: Scalar outputs, in the order of :data:`OUTPUTS`.
SCALAR_OUTPUTS = tuple(s for s in OUTPUTS if not s.per_joint)
#: The layout of the packed ``signals`` vector and the order of the output ports.
PACKED_OUTPUTS = PER_JOINT_OUTPUTS + SCALAR_OUTPUTS
#: NumPy type of a sample's or a trace's arrays, by :attr:`Signal.kind`.
TRACE_DTYPES = {"float": np.float64, "bool": np.bool_, "enum": np.int8}
#: Names of the per-joint float outputs (in A), in the order of the trace.
FLOAT_SIGNALS = tuple(s.name for s in PER_JOINT_OUTPUTS if s.kind == "float")


def names(signals: tuple[Signal, ...]) -> tuple[str, ...]:
    """The names of ``signals``, in order."""
    return tuple(s.name for s in signals)


def packed_slices(n_joints: int) -> dict[str, slice]:
    """Where each output sits in the packed ``signals`` vector of ``n_joints`` joints."""
    out = {}
    at = 0
    for s in PACKED_OUTPUTS:
        size = s.size(n_joints)
        out[s.name] = slice(at, at + size)
        at += size
    return out


def packed_size(n_joints: int) -> int:
    """Length of the packed ``signals`` vector (11 n + 4)."""
    return sum(s.size(n_joints) for s in PACKED_OUTPUTS)


def unpack_signals(data: np.ndarray, n_joints: int) -> dict[str, np.ndarray]:
    """Split logged ``signals`` (T, 11 n + 4) into arrays by output name.

    Per-joint signals come back as (T, n), ``collision_any``, ``adapt_state``,
    ``envelope_standby`` and ``envelope_armed`` as (T,); flags stay 0.0 / 1.0 floats, as on the
    ports.
    """
    data = np.asarray(data)
    size = packed_size(n_joints)
    if data.ndim != 2 or data.shape[1] != size:
        raise ValueError(f"signals: expected shape (T, {size}), got {data.shape}")
    slices = packed_slices(n_joints)
    out = {}
    for s in PACKED_OUTPUTS:
        sl = slices[s.name]
        out[s.name] = data[:, sl] if s.per_joint else data[:, sl.start]
    return out


def sensor_start_values(params) -> dict:
    """Every ``SensorParams`` field of ``params`` as an FMU start value, by variable name
    (per-joint fields as vectors): the FMU's parameters are named as the fields.

    ``n_joints`` is left out: it is the FMU's constant, fixed when it is built.
    """
    values = params.to_dict()
    del values["n_joints"]
    return values
