"""``vcs replay``: run the sensor on recorded currents.

The CSV has a header row, a time column and, per joint, a measured and a
model current column. Recognised without options (first match wins):

===========================  =====================  ===================
convention                   measured               model
===========================  =====================  ===================
this project (1-based)       ``measured_current_1``  ``model_current_1``
FMI style (1-based)          ``measured_current[1]`` ``model_current[1]``
UR RTDE (0-based)            ``actual_current_0``    ``target_current_0``
===========================  =====================  ===================

The time column is ``time``, ``t`` or ``timestamp`` (RTDE), in s. Optional
columns: ``adapt_request`` (0/1) and a ground-truth label ``label`` or
``collision_label`` (1 while a real collision is in progress): with a label,
``result.json`` scores the detections against it.

Bad input (an empty file, a missing column, a ragged row, a NaN or infinite
value, time that does not increase, sampling that is not uniform within
``tolerance``) stops with a message naming the row or the column.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcs_fmu.params import SensorParams
from vcs_fmu.results import (
    episodes,
    events_from_labels,
    score_detections,
    summary_lines,
    write_result,
)
from vcs_fmu.sensor import VirtualCollisionSensor

__all__ = [
    "CONVENTIONS",
    "LABEL_COLUMNS",
    "TIME_COLUMNS",
    "RecordedTrace",
    "cli_replay",
    "read_trace",
    "replay",
    "write_trace_csv",
]

TIME_COLUMNS = ("time", "t", "timestamp")
CONVENTIONS = (
    ("measured_current_{}", "model_current_{}", 1),
    ("measured_current[{}]", "model_current[{}]", 1),
    ("actual_current_{}", "target_current_{}", 0),
)
LABEL_COLUMNS = ("label", "collision_label")


@dataclass
class RecordedTrace:
    """Currents read from a CSV file."""

    time: np.ndarray
    measured_current: np.ndarray
    model_current: np.ndarray
    adapt_request: np.ndarray | None
    label: np.ndarray | None
    dt: float
    columns: tuple[list[str], list[str]]


def _joint_columns(header, measured_pattern, model_pattern, base):
    meas, model = [], []
    j = base
    while measured_pattern.format(j) in header:
        meas.append(measured_pattern.format(j))
        mc = model_pattern.format(j)
        if mc not in header:
            raise ValueError(f"column {mc!r}: missing (its measured column "
                             f"{measured_pattern.format(j)!r} is present)")
        model.append(mc)
        j += 1
    extra_model = model_pattern.format(j)
    if meas and extra_model in header:
        raise ValueError(f"column {extra_model!r}: extra model current without its measured "
                         f"column {measured_pattern.format(j)!r}")
    return meas, model


def read_trace(path: str | Path, time_column: str | None = None,
               measured_prefix: str | None = None, model_prefix: str | None = None,
               label_column: str | None = None, adapt_column: str | None = None,
               n_joints: int | None = None, tolerance: float = 0.05) -> RecordedTrace:
    """Read and check a recorded trace.

    Parameters
    ----------
    path : path of the CSV file.
    time_column : name of the time column (default: recognised).
    measured_prefix, model_prefix : column prefixes; the joint number (1-based,
        or 0-based if a ``...0`` column exists) is appended.
    label_column, adapt_column : optional column names.
    n_joints : expected number of joints (a different count is an error).
    tolerance : allowed deviation of each time step from the median step, as a
        fraction of it (default 5 %).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ValueError(f"{path}: the file is empty") from None
        rows = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ValueError(f"{path}: row {lineno} has {len(row)} fields, "
                                 f"the header has {len(header)}")
            rows.append((lineno, row))
    if not rows:
        raise ValueError(f"{path}: no data rows after the header")
    index = {h: k for k, h in enumerate(header)}

    if time_column is None:
        time_column = next((c for c in TIME_COLUMNS if c in index), None)
        if time_column is None:
            raise ValueError(f"{path}: no time column (looked for {', '.join(TIME_COLUMNS)})")
    elif time_column not in index:
        raise ValueError(f"{path}: column {time_column!r} (time) not found")

    if measured_prefix or model_prefix:
        if not (measured_prefix and model_prefix):
            raise ValueError("--measured-prefix and --model-prefix go together")
        base = 0 if f"{measured_prefix}0" in index else 1
        meas_cols, model_cols = _joint_columns(index, measured_prefix + "{}",
                                               model_prefix + "{}", base)
        if not meas_cols:
            raise ValueError(f"{path}: no column {measured_prefix}{base}")
    else:
        meas_cols, model_cols = [], []
        for mp, dp, base in CONVENTIONS:
            meas_cols, model_cols = _joint_columns(index, mp, dp, base)
            if meas_cols:
                break
        if not meas_cols:
            raise ValueError(f"{path}: no current columns found (expected e.g. "
                             "measured_current_1 and model_current_1, or RTDE "
                             "actual_current_0 and target_current_0)")
    if n_joints is not None and len(meas_cols) != n_joints:
        raise ValueError(f"{path}: {len(meas_cols)} joints of current columns "
                         f"({meas_cols[0]} ... {meas_cols[-1]}), the parameters say {n_joints}")

    if label_column is None:
        label_column = next((c for c in LABEL_COLUMNS if c in index), None)
    elif label_column not in index:
        raise ValueError(f"{path}: column {label_column!r} (label) not found")
    if adapt_column is None:
        adapt_column = "adapt_request" if "adapt_request" in index else None
    elif adapt_column not in index:
        raise ValueError(f"{path}: column {adapt_column!r} (adapt request) not found")

    wanted = [time_column, *meas_cols, *model_cols]
    wanted += [c for c in (adapt_column, label_column) if c]
    data = np.empty((len(rows), len(wanted)))
    for r, (lineno, row) in enumerate(rows):
        for c, name in enumerate(wanted):
            text = row[index[name]].strip()
            try:
                v = float(text)
            except ValueError:
                raise ValueError(f"{path}: row {lineno}, column {name!r}: "
                                 f"not a number: {text!r}") from None
            if not math.isfinite(v):
                raise ValueError(f"{path}: row {lineno}, column {name!r}: "
                                 f"{text} is not a finite value")
            data[r, c] = v
    time = data[:, 0]
    if time.size >= 2:
        steps = np.diff(time)
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"{path}: row {rows[k + 1][0]}: time {time[k + 1]!r} does not "
                             f"increase (previous {time[k]!r})")
        dt = float(np.median(steps))
        off = np.flatnonzero(np.abs(steps - dt) > tolerance * dt)
        if off.size:
            k = int(off[0])
            raise ValueError(f"{path}: row {rows[k + 1][0]}: time step {steps[k]:.6g} s differs "
                             f"from the sampling period {dt:.6g} s by more than "
                             f"{100 * tolerance:g} % (non-uniform sampling)")
    else:
        raise ValueError(f"{path}: needs at least 2 samples")
    n = len(meas_cols)
    col = 1 + 2 * n
    adapt = data[:, col] > 0.5 if adapt_column else None
    col += 1 if adapt_column else 0
    label = data[:, col] if label_column else None
    return RecordedTrace(time, data[:, 1:1 + n], data[:, 1 + n:1 + 2 * n], adapt, label, dt,
                         (meas_cols, model_cols))


def write_trace_csv(path: str | Path, time, signals: dict[str, np.ndarray]) -> Path:
    """Write every signal as columns (per-joint signals as ``name_1 .. name_n``)."""
    path = Path(path)
    cols = [np.asarray(time, dtype=float)[:, None]]
    names = ["time"]
    for name, arr in signals.items():
        a = np.asarray(arr)
        if a.ndim == 1:
            cols.append(a.astype(float)[:, None])
            names.append(name)
        else:
            cols.append(a.astype(float))
            names += [f"{name}_{i + 1}" for i in range(a.shape[1])]
    np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(names), comments="",
               fmt="%.9g")
    return path


def adaptation_record(sensor: VirtualCollisionSensor, rec: RecordedTrace, t, trace) -> dict:
    """``adaptation`` of result.json: requested, when Set applied and why, final coll_bias.

    Times are those of the file (its first sample at ``t[0]``).
    """
    rec_set = sensor.set_record
    shift = float(t[0])

    def at(x):
        return None if x is None else shift + x

    requested = bool(rec.adapt_request is not None and rec.adapt_request.any())
    out = {"requested": requested, "set_time": at(rec_set["set_time"]),
           "learning_end_time": at(rec_set["learning_end_time"]),
           "last_growth_time": at(rec_set["last_growth_time"]) if requested else None,
           "set_reason": rec_set["set_reason"], "coll_bias": trace.coll_bias[-1].tolist()}
    if out["set_reason"] and shift:
        out["set_reason"] += f" (times from the first sample; the file starts at {shift:g} s)"
    return out


def replay(path, params: SensorParams | None = None, out_dir=None, plots: bool = True,
           progress=None, **read_options) -> dict:
    """Run the sensor on a recorded trace and write ``result.json``, the trace, the plots.

    The sampling period of the file replaces ``params.dt``; the number of
    current columns must equal ``params.n_joints`` when params are given.
    Returns the result dict.
    """
    path = Path(path)
    rec = read_trace(path, n_joints=params.n_joints if params else None, **read_options)
    if params is None:
        params = SensorParams(n_joints=rec.measured_current.shape[1], dt=rec.dt)
    elif not math.isclose(params.dt, rec.dt, rel_tol=1e-6):
        params = params.replace(dt=rec.dt)
    sensor = VirtualCollisionSensor(params)
    trace = sensor.run(rec.measured_current, rec.model_current, rec.adapt_request,
                       progress=progress)
    t = rec.time
    trace_d = trace.as_dict()
    trace_d["time"] = t
    result = {
        "scenario": path.name,
        "sensor": "python",
        "dt": params.dt,
        "duration": float(t[-1] - t[0] + params.dt),
        "detections": [{"time": float(t[a]), "end_time": float(t[b]),
                        "axes": [int(j) + 1 for j in np.flatnonzero(trace.collision[a])]}
                       for a, b in episodes(trace.collision_any)],
        "adaptation": adaptation_record(sensor, rec, t, trace),
        "columns": {"measured": rec.columns[0], "model": rec.columns[1]},
        "sensor_params": params.to_dict(),
    }
    markers = []
    if rec.label is not None:
        events = events_from_labels(t, rec.label)
        cols, fas = score_detections(t, trace.collision, events)
        result["collisions"] = cols
        result["false_alarms"] = fas
        markers += [(e["onset_time"], "onset", "tab:purple") for e in events]
    else:
        result["collisions"] = None
        result["false_alarms"] = None
    if result["adaptation"]["set_time"] is not None:
        markers.append((result["adaptation"]["set_time"], "Set", "tab:green"))
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_result(out_dir / "result.json", result)
        signals = {"measured_current": rec.measured_current,
                   "model_current": rec.model_current}
        signals.update({k: v for k, v in trace_d.items() if k != "time"})
        write_trace_csv(out_dir / "trace.csv", t, signals)
        if plots:
            from vcs_fmu.plots import plot_sensor_joints

            onsets = [m[0] for m in markers if m[1] == "onset"]
            zoom = (onsets[0] - 0.3, onsets[0] + 0.5) if onsets else None
            result["plots"] = [str(p) for p in plot_sensor_joints(
                trace_d, out_dir, markers=markers, title=path.name, zoom=zoom)]
    return result


def cli_replay(args) -> int:
    """``vcs replay TRACE.csv [--params PARAMS.toml] [--out DIR]``."""
    params = SensorParams.from_toml(args.params) if args.params else None
    out = Path(args.out) if args.out else Path("out") / re.sub(r"\W+", "_", Path(args.trace).stem)

    def progress(k, T):
        if T > 60_000:
            print(f"\r  replay: {100 * k / T:5.1f} %", end="", flush=True)

    result = replay(args.trace, params, out, plots=not args.no_plots, progress=progress,
                    time_column=args.time_column, measured_prefix=args.measured_prefix,
                    model_prefix=args.model_prefix, label_column=args.label_column,
                    adapt_column=args.adapt_column)
    print("\r", end="")
    if result["collisions"] is None:
        dets = result["detections"]
        print(f"{result['scenario']}: {result['duration']:.2f} s replayed, "
              f"{len(dets)} detection(s)")
        for d in dets[:10]:
            print(f"  collision flagged at {d['time']:.3f} s by axes {d['axes']}")
        if len(dets) > 10:
            print(f"  ... and {len(dets) - 10} more")
    else:
        for line in summary_lines(result):
            print(line)
    print(f"  written: {out / 'result.json'}, {out / 'trace.csv'}"
          + (f", {len(result.get('plots', []))} plots in {out}" if not args.no_plots else ""))
    return 0
