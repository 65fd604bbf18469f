"""``vcs replay``: run the sensor on a recorded log, streaming.

The log (:mod:`vcs_fmu.logs`: CSV or Parquet, its columns recognised) is read
in blocks; the sensor runs block after block with its state carried over (the
C core by default, :class:`~vcs_fmu.ccore.CSensor`; the Python reference on
request, with the same ``result.json``). The replay writes the trace as it
goes (:class:`vcs_fmu.tracefile.TraceWriter`) and keeps for the result only
the samples where a collision is flagged, and for the plots a fixed number of
min/max buckets and the windows around detections
(:class:`vcs_fmu.plots.ReplayPlotData`): memory does not grow with the length
of the log. With a ground-truth label column, ``result.json`` scores the
detections against it. When the fast CSV reader meets something it does not
accept, the file is replayed again with the exact reader, which names the row
and column of the first problem (or, for a file it accepts, replays it more
slowly).
"""

from __future__ import annotations

import math
import queue
import re
import sys
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from vcs_fmu.interface import make_sensor
from vcs_fmu.logs import (
    BLOCK_ROWS,
    Clock,
    FastReaderGaveUp,
    Layout,
    is_parquet,
    log_blocks,
    open_log,
    with_dt,
)
from vcs_fmu.params import SensorParams
from vcs_fmu.results import (
    CannotSeeLog,
    CoverageLog,
    EnvelopeLog,
    coverage_lines,
    envelope_lines,
    score_flagged,
    summary_lines,
    write_result,
)
from vcs_fmu.signals import OUTPUTS

__all__ = [
    "PARQUET_ABOVE_ROWS",
    "ReplayJob",
    "cli_replay",
    "replay",
    "trace_columns",
]

#: ``--trace`` default: Parquet for logs longer than this, CSV otherwise.
PARQUET_ABOVE_ROWS = 1_000_000


@dataclass
class ReplayJob:
    """One replay: the log, how to run the sensor on it, and what to write.

    Attributes
    ----------
    path : Path
        The log.
    header : list of str
        Its column names.
    layout : Layout
        The columns the replay reads.
    rows : int
        Data rows (an upper bound for CSV).
    params : SensorParams or None
        None: ``SensorParams()`` with the log's joint count and sampling period.
    sensor : {"c", "python"}
    out_dir : Path or None
        Folder for the trace and the plots (None: nothing written).
    plots : bool
    trace_kind : {"none", "csv", "parquet"}
    tolerance : float
        Allowed deviation of each time step from the sampling period (fraction).
    block_rows : int
    progress : callable or None
        ``progress(k, T)`` after each block.
    """

    path: Path
    header: list[str]
    layout: Layout
    rows: int
    params: SensorParams | None = None
    sensor: str = "c"
    out_dir: Path | None = None
    plots: bool = False
    trace_kind: str = "none"
    tolerance: float = 0.05
    block_rows: int = BLOCK_ROWS
    progress: Any = None

    @property
    def n_joints(self) -> int:
        return len(self.layout.measured)


@dataclass
class _Pass:
    """What one pass over the log gathers for the result."""

    clock: Clock
    flags: _Flags
    labels: _LabelEvents | None
    params: SensorParams | None = None
    sensor: Any = None
    samples: int = 0
    last_coll_bias: np.ndarray | None = None
    plot: Any = None
    writer: Any = None
    envelope: Any = None             # EnvelopeLog, once the parameters are known
    blind: Any = None                # CannotSeeLog
    coverage: Any = None             # CoverageLog, likewise
    #: the last sample of the previous block: a detection flagged, a label on
    centres_state: dict = field(default_factory=lambda: {"any": False, "on": False})


# -------------------------------------------------------------------------------------
# Accumulators: flagged samples, label events
# -------------------------------------------------------------------------------------


class _Flags:
    """The samples with a collision flagged (sparse): index, time, per-joint flags."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.index: list[np.ndarray] = []
        self.time: list[np.ndarray] = []
        self.mask: list[np.ndarray] = []
        self.adapt_requested = False

    def add(self, k0: int, time, collision, adapt) -> None:
        hit = np.flatnonzero(collision.any(axis=1))
        if hit.size:
            self.index.append(k0 + hit)
            self.time.append(time[hit])
            self.mask.append(collision[hit])
        if adapt is not None and adapt.any():
            self.adapt_requested = True

    def arrays(self):
        if not self.index:
            return (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, self.n), dtype=bool))
        return (np.concatenate(self.index), np.concatenate(self.time),
                np.concatenate(self.mask))


class _LabelEvents:
    """Runs of label > 0.5 across blocks: (onset, end) times."""

    def __init__(self) -> None:
        self.events: list[list[float]] = []
        self._on = False

    def add(self, time, label) -> None:
        on = label > 0.5
        if not on.size:
            return
        prev = np.concatenate(([self._on], on[:-1]))
        nxt = np.concatenate((on[1:], [False]))       # a run open at the end: ends here for now
        starts = np.flatnonzero(on & ~prev).tolist()
        ends = np.flatnonzero(on & ~nxt).tolist()
        if self._on and on[0]:                        # the run of the previous block goes on
            self.events[-1][1] = float(time[ends.pop(0)])
        for a, e in zip(starts, ends, strict=True):
            self.events.append([float(time[a]), float(time[e])])
        self._on = bool(on[-1])



def trace_columns(n: int) -> list[tuple[str, str, int | None]]:
    """Columns of the replay's trace: (column name, signal, joint index or None)."""
    cols = [("time", "time", None)]
    for name in ("measured_current", "model_current"):
        cols += [(f"{name}_{j + 1}", name, j) for j in range(n)]
    for s in OUTPUTS:
        if s.per_joint:
            cols += [(f"{s.name}_{j + 1}", s.name, j) for j in range(n)]
        else:
            cols.append((s.name, s.name, None))
    return cols


def _trace_writer(path: Path, kind: str, n: int):
    """The trace file of the replay (:func:`trace_columns`, in the signals' types)."""
    from vcs_fmu.tracefile import TraceWriter

    kinds = {s.name: s.kind for s in OUTPUTS}
    cols = trace_columns(n)
    return TraceWriter(path, [name for name, _s, _j in cols], kind,
                       types=[kinds.get(sig, "float") for _n, sig, _j in cols])


def _write_trace_block(writer, n: int, time, meas, model, trace) -> None:
    src = {"time": time, "measured_current": meas, "model_current": model}
    columns = []
    for _name, sig, j in trace_columns(n):
        a = src[sig] if sig in src else getattr(trace, sig)
        columns.append(a if j is None else a[:, j])
    writer.write_columns(columns)


# -------------------------------------------------------------------------------------
# Replay
# -------------------------------------------------------------------------------------


def _resolve_trace_kind(trace: str | None, rows: int) -> str:
    if trace is None:
        return "parquet" if rows > PARQUET_ABOVE_ROWS else "csv"
    if trace not in ("none", "csv", "parquet"):
        raise ValueError(f"--trace: must be none, csv or parquet, got {trace!r}")
    return trace


def replay(path, params: SensorParams | None = None, out_dir=None, plots: bool = True,
           progress=None, sensor: str = "c", trace: str | None = None,
           tolerance: float = 0.05, block_rows: int = BLOCK_ROWS, **read_options) -> dict:
    """Run the sensor on a recorded log; write ``result.json``, the trace and the plots.

    Parameters
    ----------
    path : path
        CSV or Parquet (``.parquet``) log.
    params : SensorParams, optional
        The sampling period of the file replaces ``params.dt``; the number of
        current columns must equal ``params.n_joints`` when given.
    out_dir : path, optional
        Output folder, replaced whole at the end
        (:func:`vcs_fmu.outputs.atomic_output_dir`); None writes nothing.
    plots : bool
        One PNG per joint: the whole run (min/max per bucket, so peaks stay)
        and a zoom on each of the first detections.
    progress : callable, optional
        ``progress(k, T)`` after each block.
    sensor : {"c", "python"}
        The C core (default) or the Python reference: the same result.
    trace : {"none", "csv", "parquet"}, optional
        The trace file (default: Parquet above :data:`PARQUET_ABOVE_ROWS` rows).
    tolerance : float
        Allowed deviation of each time step from the sampling period, as a
        fraction of it (default 5 %).
    read_options
        ``time_column``, ``measured_prefix``, ``model_prefix``,
        ``label_column``, ``adapt_column`` (see :func:`vcs_fmu.logs.read_trace`).

    Returns
    -------
    dict
        The result (as written to ``result.json``).

    Examples
    --------
    A log of a synthetic robot, written as a controller would, replayed:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from vcs_fmu import SensorParams
    >>> from vcs_fmu.replay import replay
    >>> from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
    >>> from vcs_fmu.tracefile import write_signals_csv
    >>> trace = inject_collision(cyclic_currents(n_joints=2, cycles=4, seed=1), 6.4, joints=(1,),
    ...                          duration_s=0.2)      # a contact of 0.2 s on joint 2
    >>> log = Path(tempfile.mkdtemp()) / "run.csv"
    >>> _ = write_signals_csv(log, trace.time, {"measured_current": trace.measured_current,
    ...                                         "model_current": trace.model_current,
    ...                                         "adapt_request": (trace.time >= 0.5) * 1.0})
    >>> result = replay(log, SensorParams(n_joints=2, learning_cycles=2, cycle_period_s=2.0))
    >>> result["detections"]               # without a label column: every flagged episode
    [{'time': 6.412, 'end_time': 6.676, 'axes': [2]}]
    """
    path = Path(path)
    header, layout, rows = open_log(path, read_options, params.n_joints if params else None)
    trace_kind = _resolve_trace_kind(trace, rows)
    if sensor not in ("c", "python"):
        raise ValueError(f"--sensor: must be c or python, got {sensor!r}")
    job = ReplayJob(path, header, layout, rows, params=params, sensor=sensor,
                    progress=progress, tolerance=tolerance, block_rows=block_rows)
    if out_dir is None:
        return _replay_pass(job)
    from vcs_fmu.outputs import atomic_output_dir

    with atomic_output_dir(out_dir) as tmp:
        job.out_dir, job.plots, job.trace_kind = Path(tmp), plots, trace_kind
        result = _replay_pass(job)
        out = Path(out_dir)
        if "plots" in result:
            result["plots"] = [str(out / Path(p).name) for p in result["plots"]]
        if result.get("trace_file"):
            result["trace_file"] = str(out / Path(result["trace_file"]).name)
        write_result(tmp / "result.json", result)
    return result


def _replay_pass(job: ReplayJob) -> dict:
    fast = not is_parquet(job.path)
    while True:
        try:
            return _result(job, _replay_blocks(job, fast))
        except FastReaderGaveUp:
            fast = False    # again, with the exact reader (it names the row)


def _start(job: ReplayJob, run: _Pass) -> None:
    """At the first block: the parameters (dt from the log), the sensor, the outputs."""
    from vcs_fmu.plots import PLOT_BUCKETS, ReplayPlotData

    dt = run.clock.dt
    params = job.params
    try:
        if params is None:
            params = SensorParams(n_joints=job.n_joints, dt=dt)
        elif not math.isclose(params.dt, dt, rel_tol=1e-6):
            params = params.replace(dt=dt)
    except ValueError as exc:
        raise ValueError(f"{job.path}: sampled every {dt:g} s ({1.0 / dt:g} Hz), which the "
                         f"sensor's parameters do not allow: {exc}") from None
    run.params = params
    run.sensor = make_sensor(job.sensor, params)
    if job.out_dir is not None and job.trace_kind != "none":
        name = "trace.parquet" if job.trace_kind == "parquet" else "trace.csv"
        run.writer = _trace_writer(Path(job.out_dir) / name, job.trace_kind, job.n_joints)
    if job.out_dir is not None and job.plots:
        run.plot = ReplayPlotData(job.n_joints, -(-job.rows // PLOT_BUCKETS), dt)


def _plot_centres(run: _Pass, k: int, tr, label) -> list[int]:
    """Sample numbers of the zoom centres in a block: detections (and labelled onsets)."""
    seen = run.centres_state
    any_ = tr.collision_any.astype(bool)
    centres = (k + np.flatnonzero(any_ & ~np.concatenate(([seen["any"]], any_[:-1])))).tolist()
    if label is not None:
        on = label > 0.5
        starts = np.flatnonzero(on & ~np.concatenate(([seen["on"]], on[:-1])))
        centres = sorted(centres + (k + starts).tolist())
        seen["on"] = bool(on[-1])
    seen["any"] = bool(any_[-1])
    return centres


class _BufferPool:
    """Trace buffers of the C core (:meth:`CSensor.trace_buffers`) that the blocks reuse:
    at most ``size`` sets, each back in the pool once the trace writer is done with it,
    so no block writes into fresh pages and memory stays flat."""

    def __init__(self, n: int, rows: int, size: int) -> None:
        self.n, self.rows, self.size = n, rows, size
        self.made = 0
        self.free: queue.SimpleQueue = queue.SimpleQueue()

    def take(self, T: int) -> dict[str, np.ndarray]:
        from vcs_fmu.ccore import CSensor

        if self.made < self.size and self.free.empty():
            self.made += 1
            bufs = None
        else:
            bufs = self.free.get()         # waits for the writer to give one back
        if bufs is None or bufs["residue"].shape[0] < T:
            bufs = CSensor.trace_buffers(max(T, self.rows), self.n)
        return bufs

    def give(self, bufs: dict[str, np.ndarray]) -> None:
        self.free.put(bufs)


#: Blocks the reader thread reads ahead and the trace writer thread lags behind.
PIPELINE_DEPTH = 1


def _replay_blocks(job: ReplayJob, fast: bool) -> _Pass:
    """One pass over the log: the reader (a thread, :func:`vcs_fmu.pipeline.prefetch`),
    the sensor (this thread) and the trace writer (a thread,
    :class:`vcs_fmu.pipeline.BackgroundWriter`) work on consecutive blocks at once."""
    from vcs_fmu.pipeline import BackgroundWriter, prefetch

    n = job.n_joints
    layout = job.layout
    run = _Pass(Clock(job.path, job.tolerance), _Flags(n),
                _LabelEvents() if layout.label else None)
    ahead = prefetch(log_blocks(job.path, job.header, layout, job.block_rows, fast),
                     PIPELINE_DEPTH)
    blocks = with_dt(ahead, run.clock, job.path)
    pool = None
    behind = None
    try:
        for rows, block in blocks:
            time = block[:, 0]
            run.clock.check(time, rows)
            if run.sensor is None:
                _start(job, run)
                if run.writer is not None:
                    behind = BackgroundWriter(partial(_write_trace_block, run.writer, n),
                                              PIPELINE_DEPTH)
                # with a writer behind, a set per block in flight, one being filled
                pool = _BufferPool(n, job.block_rows,
                                   1 if behind is None else PIPELINE_DEPTH + 2)
            meas = np.ascontiguousarray(block[:, 1:1 + n])
            model = np.ascontiguousarray(block[:, 1 + n:1 + 2 * n])
            col = 1 + 2 * n
            adapt = block[:, col] > 0.5 if layout.adapt else None
            col += 1 if layout.adapt else 0
            label = block[:, col] if layout.label else None
            buffers = None
            if job.sensor == "c":
                # outputs into buffers of the pool (no fresh pages); everything kept
                # from a block below is a copy
                buffers = pool.take(time.shape[0])
                tr = run.sensor.run(meas, model, adapt, out=buffers)
            else:
                tr = run.sensor.run(meas, model, adapt)
            k = run.samples
            run.flags.add(k, time, tr.collision, adapt)
            if run.envelope is None:
                run.envelope = EnvelopeLog(run.params.cycle_envelope)
            run.envelope.add(time, tr.envelope_standby, tr.envelope_collision,
                             tr.envelope_armed)
            if run.coverage is None:
                run.coverage = CoverageLog(run.params.n_joints, run.params.startup_hold_s)
            run.coverage.add(time, tr.joint_state, tr.input_fault, tr.envelope_tested,
                             tr.envelope_armed)
            if run.blind is None:
                run.blind = CannotSeeLog()
            run.blind.add(time, tr.cannot_see)
            if run.labels is not None:
                run.labels.add(time, label)
            if run.plot is not None:
                run.plot.add(k, time, tr, _plot_centres(run, k, tr, label))
            run.last_coll_bias = tr.coll_bias[-1].copy()
            run.samples = k + time.shape[0]
            if behind is not None:
                behind.submit(time, meas, model, tr,
                              done=None if buffers is None else partial(pool.give, buffers))
            elif buffers is not None:
                pool.give(buffers)
            if job.progress is not None:
                job.progress(run.samples, max(run.samples, job.rows))
        if behind is not None:
            behind.close()
    finally:
        blocks.close()
        ahead.close()
        if behind is not None:
            try:
                behind.close()
            except Exception:  # noqa: BLE001 - the error in flight wins
                pass
        if run.writer is not None:
            run.writer.close()
    return run


def _result(job: ReplayJob, run: _Pass) -> dict:
    path, params, layout, clock = job.path, run.params, job.layout, run.clock
    flags, labels, sensor = run.flags, run.labels, run.sensor
    index, ftime, fmask = flags.arrays()
    eps = _episodes_sparse(index)
    t0 = clock.first
    set_time = sensor.set_time
    rec_set = sensor.set_record          # when Set applied and why (Section 4)

    def at(x):
        return None if x is None else float(t0 + x)

    result = {
        "scenario": path.name,
        "sensor": job.sensor,
        "dt": params.dt,
        "samples": run.samples,
        "duration": float(clock.last - t0 + params.dt),
        "detections": [{"time": float(ftime[a]), "end_time": float(ftime[b]),
                        "axes": [int(j) + 1 for j in np.flatnonzero(fmask[a:b + 1].any(axis=0))]}
                       for a, b in eps],
        "adaptation": {
            "requested": flags.adapt_requested,
            "set_time": None if set_time is None else float(t0 + set_time),
            "learning_end_time": at(rec_set["learning_end_time"]),
            "last_growth_time": (at(rec_set["last_growth_time"]) if flags.adapt_requested
                                 else None),
            "set_by": rec_set["set_by"],
            "set_reason": (None if rec_set["set_reason"] is None else rec_set["set_reason"]
                           + (f" (times from the first sample; the log starts at {t0:g} s)"
                              if t0 else "")),
            "coll_bias": np.asarray(run.last_coll_bias).tolist(),
        },
        "envelope": None if run.envelope is None else run.envelope.record(),
        "cannot_see": (CannotSeeLog() if run.blind is None else run.blind).record(),
        "coverage": None if run.coverage is None else run.coverage.record(),
        "columns": {"measured": layout.measured, "model": layout.model},
        "sensor_params": params.to_dict(),
    }
    markers = []
    if labels is not None:
        events = [{"onset_time": a, "end_time": b, "obstacle": "label",
                   "peak_contact_force": None} for a, b in labels.events]
        cols, fas = score_flagged(index, ftime, fmask, events)
        result["collisions"] = cols
        result["false_alarms"] = fas
        markers += [(e["onset_time"], "onset", "tab:purple") for e in events]
    else:
        result["collisions"] = None
        result["false_alarms"] = None
    if result["adaptation"]["set_time"] is not None:
        markers.append((result["adaptation"]["set_time"], "Set", "tab:green"))
    if run.writer is not None:
        result["trace_file"] = str(run.writer.path)
    if run.plot is not None:
        from vcs_fmu.plots import plot_replay_joints

        whole, zooms = run.plot.finish()
        result["plots"] = [str(p) for p in plot_replay_joints(
            whole, zooms, job.out_dir, markers=markers, title=path.name)]
    return result


def _episodes_sparse(index: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) positions in ``index`` of each run of consecutive samples."""
    if index.size == 0:
        return []
    brk = np.flatnonzero(np.diff(index) != 1)
    starts = np.concatenate(([0], brk + 1))
    ends = np.concatenate((brk, [index.size - 1]))
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


# -------------------------------------------------------------------------------------
# Command line
# -------------------------------------------------------------------------------------


def _params_from_file(path: str) -> SensorParams:
    """``--params``: every error names the file."""
    try:
        return SensorParams.from_toml(path)
    except ValueError as exc:
        msg = str(exc)
        if not msg.startswith(str(path)):
            msg = f"{path}: {msg}"
        raise ValueError(re.sub(r"np\.\w+\(([^()]*)\)", r"\1", msg)) from None


def cli_replay(args) -> int:
    """``vcs replay LOG [--params P.toml] [--out DIR] [--sensor c|python] [--trace ...]``."""
    params = _params_from_file(args.params) if args.params else None
    out = Path(args.out) if args.out else Path("out") / re.sub(r"\W+", "_", Path(args.trace).stem)
    tty = sys.stdout.isatty()

    def progress(k, T):
        if tty and T > 60_000:
            print(f"\r  replay: {100 * k / T:5.1f} %", end="", flush=True)

    result = replay(args.trace, params, out, plots=not args.no_plots, progress=progress,
                    sensor=args.sensor, trace=args.trace_format,
                    time_column=args.time_column, measured_prefix=args.measured_prefix,
                    model_prefix=args.model_prefix, label_column=args.label_column,
                    adapt_column=args.adapt_column)
    if tty:
        print("\r", end="")
    if result["collisions"] is None:
        dets = result["detections"]
        print(f"{result['scenario']}: {result['duration']:.2f} s replayed with the "
              f"{result['sensor']} sensor, {len(dets)} detection(s)")
        for d in dets[:10]:
            print(f"  collision flagged at {d['time']:.3f} s by axes {d['axes']}")
        if len(dets) > 10:
            print(f"  ... and {len(dets) - 10} more")
        for line in envelope_lines(result) + coverage_lines(result):
            print(line)
    else:
        for line in summary_lines(result):
            print(line)
    written = [str(out / "result.json")]
    if result.get("trace_file"):
        written.append(result["trace_file"])
    if result.get("plots"):
        written.append(f"{len(result['plots'])} plots in {out}")
    print("  written: " + ", ".join(written))
    return 0
