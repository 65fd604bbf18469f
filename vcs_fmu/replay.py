"""``vcs replay``: run the sensor on recorded currents, streaming.

The log is a CSV file with a header row, or a Parquet file (by extension,
``.parquet`` / ``.pq``), with a time column and, per joint, a measured and a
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
``tolerance``) stops with a message naming the file and the row or the column.
Rows are numbered as lines of the file (the header is row 1); in a Parquet
file, as data rows from 1.

Streaming
---------
:func:`replay` reads the log in blocks (pyarrow's streaming CSV reader, or
Parquet row batches), runs the sensor block after block with its state
carried over (the C core by default, :class:`~vcs_fmu.ccore.CSensor`; the
Python reference on request, with the same ``result.json``), writes the
trace as it goes and keeps for the result only the samples where a
collision is flagged, and for the plots a fixed number of min/max buckets
and the windows around detections: memory does not grow with the length of
the log. The sampling period is the median time step of the first
:data:`DT_ROWS` rows; every step of the file must be within ``tolerance``
of it. When the fast CSV reader meets something it does not accept (an
empty field, a ragged row, text), the file is read again with Python's
``csv`` module, which names the row and column of the first problem (or,
for a file it accepts, replays it more slowly).
"""

from __future__ import annotations

import csv
import math
import re
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vcs_fmu.params import SensorParams
from vcs_fmu.results import score_flagged, summary_lines, write_result
from vcs_fmu.signals import OUTPUTS

__all__ = [
    "BLOCK_ROWS",
    "CONVENTIONS",
    "DT_ROWS",
    "LABEL_COLUMNS",
    "PARQUET_ABOVE_ROWS",
    "TIME_COLUMNS",
    "RecordedTrace",
    "cli_replay",
    "read_trace",
    "replay",
    "trace_columns",
    "write_trace_csv",
]

TIME_COLUMNS = ("time", "t", "timestamp")
CONVENTIONS = (
    ("measured_current_{}", "model_current_{}", 1),
    ("measured_current[{}]", "model_current[{}]", 1),
    ("actual_current_{}", "target_current_{}", 0),
)
LABEL_COLUMNS = ("label", "collision_label")
#: Rows per block of the streaming replay (memory per block: a few MB per joint).
BLOCK_ROWS = 65_536
#: The sampling period is the median step of this many first rows.
DT_ROWS = 10_000
#: ``--trace`` default: Parquet for logs longer than this, CSV otherwise.
PARQUET_ABOVE_ROWS = 1_000_000
#: Zoom panels per plot: the first detections (and labelled onsets).
MAX_ZOOMS = 8
ZOOM_BEFORE_S = 0.3
ZOOM_AFTER_S = 0.5
#: Buckets (min and max each) of the whole-run plot.
PLOT_BUCKETS = 2000
PARQUET_SUFFIXES = (".parquet", ".pq")


@dataclass
class RecordedTrace:
    """Currents read from a log file (whole, for small logs and tests)."""

    time: np.ndarray
    measured_current: np.ndarray
    model_current: np.ndarray
    adapt_request: np.ndarray | None
    label: np.ndarray | None
    dt: float
    columns: tuple[list[str], list[str]]


# -------------------------------------------------------------------------------------
# Columns
# -------------------------------------------------------------------------------------


def _joint_columns(path, header, measured_pattern, model_pattern, base):
    meas, model = [], []
    j = base
    while measured_pattern.format(j) in header:
        meas.append(measured_pattern.format(j))
        mc = model_pattern.format(j)
        if mc not in header:
            raise ValueError(f"{path}: column {mc!r}: missing (its measured column "
                             f"{measured_pattern.format(j)!r} is present)")
        model.append(mc)
        j += 1
    extra_model = model_pattern.format(j)
    if meas and extra_model in header:
        raise ValueError(f"{path}: column {extra_model!r}: extra model current without its "
                         f"measured column {measured_pattern.format(j)!r}")
    return meas, model


@dataclass
class _Layout:
    """Which columns of the file the replay reads, in the order of a block."""

    time: str
    measured: list[str]
    model: list[str]
    adapt: str | None
    label: str | None

    @property
    def wanted(self) -> list[str]:
        return [self.time, *self.measured, *self.model,
                *[c for c in (self.adapt, self.label) if c]]


def _layout(path: Path, header: list[str], time_column=None, measured_prefix=None,
            model_prefix=None, label_column=None, adapt_column=None,
            n_joints=None) -> _Layout:
    index = set(header)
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
        meas_cols, model_cols = _joint_columns(path, index, measured_prefix + "{}",
                                               model_prefix + "{}", base)
        if not meas_cols:
            raise ValueError(f"{path}: no column {measured_prefix}{base}")
    else:
        meas_cols, model_cols = [], []
        for mp, dp, base in CONVENTIONS:
            meas_cols, model_cols = _joint_columns(path, index, mp, dp, base)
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
    return _Layout(time_column, meas_cols, model_cols, adapt_column, label_column)


# -------------------------------------------------------------------------------------
# Readers: blocks of (first row number, float64 array rows x wanted)
# -------------------------------------------------------------------------------------


class _FastReaderGaveUp(Exception):
    """The fast CSV reader met input it does not accept: read again with ``csv``."""


def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() in PARQUET_SUFFIXES


def _csv_header(path: Path) -> list[str]:
    with path.open(newline="") as fh:
        try:
            return [h.strip() for h in next(csv.reader(fh))]
        except StopIteration:
            raise ValueError(f"{path}: the file is empty") from None


def _count_lines(path: Path) -> int:
    """Lines of a file (a last line without newline counts), in 8 MB reads."""
    n, last = 0, b"\n"
    with path.open("rb") as fh:
        while chunk := fh.read(1 << 23):
            n += chunk.count(b"\n")
            last = chunk[-1:]
    return n + (last != b"\n")


def _csv_blocks_fast(path: Path, header: list[str], wanted: list[str],
                     block_rows: int) -> Iterator[tuple[int | None, np.ndarray]]:
    import pyarrow as pa
    import pyarrow.csv as pacsv

    if len(set(header)) != len(header):
        raise _FastReaderGaveUp   # duplicate names: the csv reader takes the first
    try:
        reader = pacsv.open_csv(
            path,
            read_options=pacsv.ReadOptions(column_names=header, skip_rows=1,
                                           block_size=1 << 22),
            parse_options=pacsv.ParseOptions(newlines_in_values=False),
            convert_options=pacsv.ConvertOptions(
                include_columns=wanted, column_types={c: pa.float64() for c in wanted}))
        for batch in reader:
            if batch.num_rows == 0:
                continue
            cols = []
            for c in wanted:
                arr = batch.column(c)
                if arr.null_count:
                    raise _FastReaderGaveUp
                cols.append(arr.to_numpy(zero_copy_only=False))
            block = np.column_stack(cols)
            if not np.isfinite(block).all():
                raise _FastReaderGaveUp
            for a in range(0, block.shape[0], block_rows):
                yield None, block[a:a + block_rows]
    except pa.ArrowInvalid:
        raise _FastReaderGaveUp from None


def _csv_blocks_exact(path: Path, header: list[str], wanted: list[str],
                      block_rows: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Python's csv module: every row checked, messages with row and column."""
    index = {}
    for k, h in enumerate(header):
        index.setdefault(h, k)
    cols = [index[name] for name in wanted]
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        next(reader)
        rows, linenos = [], []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ValueError(f"{path}: row {lineno} has {len(row)} fields, "
                                 f"the header has {len(header)}")
            values = []
            for name, c in zip(wanted, cols, strict=True):
                text = row[c].strip()
                try:
                    v = float(text)
                except ValueError:
                    raise ValueError(f"{path}: row {lineno}, column {name!r}: "
                                     f"not a number: {text!r}") from None
                if not math.isfinite(v):
                    raise ValueError(f"{path}: row {lineno}, column {name!r}: "
                                     f"{text} is not a finite value")
                values.append(v)
            rows.append(values)
            linenos.append(lineno)
            if len(rows) == block_rows:
                yield np.array(linenos), np.array(rows, dtype=float)
                rows, linenos = [], []
        if rows:
            yield np.array(linenos), np.array(rows, dtype=float)


def _parquet_blocks(path: Path, wanted: list[str],
                    block_rows: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(path)
    first = 1
    for batch in pf.iter_batches(batch_size=block_rows, columns=wanted):
        cols = []
        for name in wanted:
            arr = batch.column(name)
            try:
                a = arr.to_numpy(zero_copy_only=False).astype(float)
            except (TypeError, ValueError):
                raise ValueError(f"{path}: column {name!r}: not numeric "
                                 f"(type {arr.type})") from None
            cols.append(a)
        block = np.column_stack(cols)
        rows = np.arange(first, first + block.shape[0])
        bad = ~np.isfinite(block)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            what = "empty" if batch.column(wanted[c]).is_null()[int(r)].as_py() else \
                f"{block[r, c]} is not a finite value"
            raise ValueError(f"{path}: row {int(rows[r])}, column {wanted[c]!r}: {what}")
        yield rows, block
        first += block.shape[0]


# -------------------------------------------------------------------------------------
# Time checks across blocks
# -------------------------------------------------------------------------------------


class _Clock:
    """Checks that time increases uniformly; finds dt from the first rows."""

    def __init__(self, path: Path, tolerance: float) -> None:
        self.path = path
        self.tolerance = tolerance
        self.dt: float | None = None
        self.last: float | None = None
        self.last_row = None
        self.first: float | None = None

    def set_dt(self, time: np.ndarray, rows) -> None:
        steps = np.diff(time[:DT_ROWS])
        self._check_increasing(time[:DT_ROWS], steps, rows)
        self.dt = float(np.median(steps))

    def _row(self, rows, k):
        return None if rows is None else int(rows[k])

    def _check_increasing(self, time, steps, rows):
        bad = np.flatnonzero(steps <= 0)
        if bad.size:
            k = int(bad[0])
            if rows is None:
                raise _FastReaderGaveUp
            raise ValueError(f"{self.path}: row {self._row(rows, k + 1)}: time "
                             f"{float(time[k + 1])!r} does not increase "
                             f"(previous {float(time[k])!r})")

    def check(self, time: np.ndarray, rows) -> None:
        """Check a block (with the last time of the previous one)."""
        if self.first is None:
            self.first = float(time[0])
        if self.last is not None:
            time_ext = np.concatenate(([self.last], time))
            rows_ext = None if rows is None else np.concatenate(([self.last_row], rows))
        else:
            time_ext, rows_ext = time, rows
        steps = np.diff(time_ext)
        self._check_increasing(time_ext, steps, rows_ext)
        dt = self.dt
        off = np.flatnonzero(np.abs(steps - dt) > self.tolerance * dt)
        if off.size:
            if rows_ext is None:
                raise _FastReaderGaveUp
            k = int(off[0])
            raise ValueError(f"{self.path}: row {self._row(rows_ext, k + 1)}: time step "
                             f"{float(steps[k]):.6g} s differs from the sampling period "
                             f"{dt:.6g} s by more than {100 * self.tolerance:g} % "
                             f"(non-uniform sampling)")
        self.last = float(time[-1])
        self.last_row = None if rows is None else rows[-1]


def _with_dt(blocks, clock: _Clock, path: Path):
    """Gather the first DT_ROWS + 1 rows to find dt, then pass the blocks on."""
    head, head_rows, n = [], [], 0
    it = iter(blocks)
    for rows, block in it:
        head.append(block)
        head_rows.append(rows)
        n += block.shape[0]
        if n > DT_ROWS:
            break
    if n == 0:
        raise ValueError(f"{path}: no data rows after the header")
    first = np.concatenate(head)
    rows0 = None if head_rows[0] is None else np.concatenate(head_rows)
    if first.shape[0] < 2:
        raise ValueError(f"{path}: needs at least 2 samples")
    clock.set_dt(first[:, 0], rows0)
    yield rows0, first
    yield from it


# -------------------------------------------------------------------------------------
# Accumulators: result, plots, trace file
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


_PLOT_KEYS = ("residue", "threshold", "threshold_ident")


class _PlotData:
    """Min/max buckets of the whole run, and the windows around detections."""

    def __init__(self, n: int, bucket: int, dt: float) -> None:
        self.n = n
        self.bucket = max(1, bucket)
        self.dt = dt
        self.t0: list[np.ndarray] = []
        self.lo: dict[str, list[np.ndarray]] = {k: [] for k in _PLOT_KEYS}
        self.hi: dict[str, list[np.ndarray]] = {k: [] for k in _PLOT_KEYS}
        self.col: list[np.ndarray] = []
        self.state: list[np.ndarray] = []
        self._tail: dict[str, np.ndarray] | None = None
        self.before = int(round(ZOOM_BEFORE_S / dt))
        self.after = int(round(ZOOM_AFTER_S / dt))
        self._hist: dict[str, np.ndarray] | None = None
        self._hist_k0 = 0
        self.zooms: list[dict] = []     # {"centre", "k0", "k1", "parts"}

    def _rows(self, time, trace) -> dict[str, np.ndarray]:
        d = {"time": time, "residue": np.abs(trace.residue), "threshold": trace.threshold,
             "threshold_ident": trace.threshold_ident, "collision": trace.collision,
             "joint_state": trace.joint_state}
        return d

    def add(self, k0: int, time, trace, centres) -> None:
        rows = self._rows(time, trace)
        self._add_buckets(rows)
        self._add_zooms(k0, rows, centres)

    def _add_buckets(self, rows) -> None:
        if self._tail is not None:
            rows = {k: np.concatenate((self._tail[k], v)) for k, v in rows.items()}
        T = rows["time"].shape[0]
        m = T // self.bucket
        cut = m * self.bucket
        self._tail = {k: v[cut:].copy() for k, v in rows.items()}   # rows may be views
        if m == 0:
            return
        b = self.bucket
        self.t0.append(rows["time"][:cut:b])
        for k in _PLOT_KEYS:
            v = rows[k][:cut].reshape(m, b, self.n)
            self.lo[k].append(v.min(axis=1))
            self.hi[k].append(v.max(axis=1))
        self.col.append(rows["collision"][:cut].reshape(m, b, self.n).any(axis=1))
        self.state.append(rows["joint_state"][:cut].reshape(m, b, self.n).max(axis=1))

    def _add_zooms(self, k0, rows, centres) -> None:
        for c in centres:
            if len(self.zooms) >= MAX_ZOOMS:
                break
            if self.zooms and c <= self.zooms[-1]["k1"] - self.after // 2:
                continue    # inside the last window
            self.zooms.append({"k0": max(0, c - self.before), "k1": c + self.after,
                               "parts": [], "next": max(0, c - self.before)})
        hist = self._hist
        if hist is not None:
            data = {k: np.concatenate((hist[k], v)) for k, v in rows.items()}
            g0 = self._hist_k0
        else:
            data, g0 = rows, k0
        g1 = g0 + data["time"].shape[0]
        for z in self.zooms:
            a, b = max(z["next"], g0), min(z["k1"], g1)
            if a < b:
                z["parts"].append({k: v[a - g0:b - g0].copy() for k, v in data.items()})
                z["next"] = b
        keep = min(self.before, g1 - g0)
        self._hist = {k: v[g1 - g0 - keep:].copy() for k, v in data.items()}
        self._hist_k0 = g1 - keep

    def finish(self):
        if self._tail is not None and self._tail["time"].shape[0]:
            b, self.bucket = self.bucket, self._tail["time"].shape[0]
            tail, self._tail = self._tail, None
            self._add_buckets(tail)
            self.bucket = b
        whole = {"time": np.concatenate(self.t0) if self.t0 else np.zeros(0),
                 "collision": np.concatenate(self.col) if self.col else None,
                 "joint_state": np.concatenate(self.state) if self.state else None}
        for k in _PLOT_KEYS:
            whole[k + "_lo"] = np.concatenate(self.lo[k]) if self.lo[k] else None
            whole[k + "_hi"] = np.concatenate(self.hi[k]) if self.hi[k] else None
        zooms = []
        for z in self.zooms:
            if z["parts"]:
                zooms.append({k: np.concatenate([p[k] for p in z["parts"]])
                              for k in z["parts"][0]})
        return whole, zooms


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


class _TraceWriter:
    """The trace file, written block after block (CSV or Parquet)."""

    def __init__(self, path: Path, kind: str, n: int) -> None:
        import pyarrow as pa

        self.kind = kind
        self.cols = trace_columns(n)
        kinds = {s.name: s.kind for s in OUTPUTS}
        types = {"float": pa.float64(), "bool": pa.uint8(), "enum": pa.int8()}
        fields = []
        for name, sig, _j in self.cols:
            fields.append(pa.field(name, types[kinds.get(sig, "float")]))
        self.schema = pa.schema(fields)
        self.path = path
        if kind == "parquet":
            import pyarrow.parquet as pq

            # no dictionary pages: 5 x faster to write noisy floats, and smaller with zstd
            self._w = pq.ParquetWriter(path, self.schema, compression="zstd",
                                       use_dictionary=False)
        else:
            import pyarrow.csv as pacsv

            self._fh = path.open("wb")
            self._fh.write((",".join(n for n, _, _ in self.cols) + "\n").encode())
            self._w = pacsv.CSVWriter(self._fh, self.schema,
                                      write_options=pacsv.WriteOptions(include_header=False))

    def write(self, time, meas, model, trace) -> None:
        import pyarrow as pa

        src = {"time": time, "measured_current": meas, "model_current": model}
        arrays = []
        for (_name, sig, j), field in zip(self.cols, self.schema, strict=True):
            a = src[sig] if sig in src else getattr(trace, sig)
            a = a if j is None else a[:, j]
            arrays.append(pa.array(np.ascontiguousarray(a).astype(field.type.to_pandas_dtype(),
                                                                    copy=False)))
        self._w.write_table(pa.Table.from_arrays(arrays, schema=self.schema))

    def close(self) -> None:
        self._w.close()
        if self.kind == "csv":
            self._fh.close()


# -------------------------------------------------------------------------------------
# Replay
# -------------------------------------------------------------------------------------


def _make_sensor(params: SensorParams, kind: str):
    if kind == "python":
        from vcs_fmu.sensor import VirtualCollisionSensor

        return VirtualCollisionSensor(params)
    if kind == "c":
        from vcs_fmu.ccore import CSensor

        return CSensor(params)
    raise ValueError(f"--sensor: must be c or python, got {kind!r}")


def _resolve_trace_kind(trace: str | None, rows: int) -> str:
    if trace is None:
        return "parquet" if rows > PARQUET_ABOVE_ROWS else "csv"
    if trace not in ("none", "csv", "parquet"):
        raise ValueError(f"--trace: must be none, csv or parquet, got {trace!r}")
    return trace


def _open_log(path: Path, read_options: dict, n_joints):
    """Header, layout and row count (upper bound for CSV) of a log."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected a log file")
    if _is_parquet(path):
        import pyarrow.parquet as pq

        try:
            pf = pq.ParquetFile(path)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several kinds
            raise ValueError(f"{path}: not a readable Parquet file ({exc})") from None
        header = list(pf.schema_arrow.names)
        rows = pf.metadata.num_rows
        if rows == 0:
            raise ValueError(f"{path}: no data rows")
    else:
        header = _csv_header(path)
        rows = max(0, _count_lines(path) - 1)
    return header, _layout(path, header, n_joints=n_joints, **read_options), rows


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
        ``label_column``, ``adapt_column`` (see :func:`read_trace`).

    Returns
    -------
    dict
        The result (as written to ``result.json``).
    """
    path = Path(path)
    header, layout, rows_est = _open_log(path, read_options,
                                         params.n_joints if params else None)
    trace_kind = _resolve_trace_kind(trace, rows_est)
    if sensor not in ("c", "python"):
        raise ValueError(f"--sensor: must be c or python, got {sensor!r}")
    if out_dir is None:
        return _replay_pass(path, header, layout, rows_est, params, None, False, progress,
                            sensor, "none", tolerance, block_rows)
    from vcs_fmu.outputs import atomic_output_dir

    with atomic_output_dir(out_dir) as tmp:
        result = _replay_pass(path, header, layout, rows_est, params, tmp, plots, progress,
                              sensor, trace_kind, tolerance, block_rows)
        out = Path(out_dir)
        if "plots" in result:
            result["plots"] = [str(out / Path(p).name) for p in result["plots"]]
        if result.get("trace_file"):
            result["trace_file"] = str(out / Path(result["trace_file"]).name)
        write_result(tmp / "result.json", result)
    return result


def _replay_pass(path, header, layout, rows_est, params, out_dir, plots, progress, sensor,
                 trace_kind, tolerance, block_rows) -> dict:
    fast = not _is_parquet(path)
    while True:
        try:
            return _replay_blocks(path, header, layout, rows_est, params, out_dir, plots,
                                  progress, sensor, trace_kind, tolerance, block_rows, fast)
        except _FastReaderGaveUp:
            fast = False    # again, with the exact reader (it names the row)


def _blocks(path, header, layout, block_rows, fast):
    wanted = layout.wanted
    if _is_parquet(path):
        return _parquet_blocks(path, wanted, block_rows)
    if fast:
        return _csv_blocks_fast(path, header, wanted, block_rows)
    return _csv_blocks_exact(path, header, wanted, block_rows)


def _replay_blocks(path, header, layout, rows_est, params, out_dir, plots, progress,
                   sensor_kind, trace_kind, tolerance, block_rows, fast) -> dict:
    n = len(layout.measured)
    clock = _Clock(path, tolerance)
    blocks = _with_dt(_blocks(path, header, layout, block_rows, fast), clock, path)
    sensor = writer = None
    k = 0
    flags = _Flags(n)
    labels = _LabelEvents() if layout.label else None
    plot = None
    last_cb = None
    prev_any = prev_on = False
    buffers = None
    try:
        for rows, block in blocks:
            time = block[:, 0]
            clock.check(time, rows)
            if sensor is None:
                dt = clock.dt
                if params is None:
                    params = SensorParams(n_joints=n, dt=dt)
                elif not math.isclose(params.dt, dt, rel_tol=1e-6):
                    params = params.replace(dt=dt)
                sensor = _make_sensor(params, sensor_kind)
                if out_dir is not None and trace_kind != "none":
                    name = "trace.parquet" if trace_kind == "parquet" else "trace.csv"
                    writer = _TraceWriter(Path(out_dir) / name, trace_kind, n)
                if out_dir is not None and plots:
                    plot = _PlotData(n, -(-rows_est // PLOT_BUCKETS), dt)
            meas = np.ascontiguousarray(block[:, 1:1 + n])
            model = np.ascontiguousarray(block[:, 1 + n:1 + 2 * n])
            col = 1 + 2 * n
            adapt = block[:, col] > 0.5 if layout.adapt else None
            col += 1 if layout.adapt else 0
            label = block[:, col] if layout.label else None
            if sensor_kind == "c":
                # outputs into the same buffers block after block (no fresh pages);
                # everything kept from a block below is a copy
                if buffers is None or buffers["residue"].shape[0] < time.shape[0]:
                    buffers = sensor.trace_buffers(max(time.shape[0], block_rows), n)
                tr = sensor.run(meas, model, adapt, out=buffers)
            else:
                tr = sensor.run(meas, model, adapt)
            flags.add(k, time, tr.collision, adapt)
            if labels is not None:
                labels.add(time, label)
            if writer is not None:
                writer.write(time, meas, model, tr)
            if plot is not None:
                any_ = tr.collision_any.astype(bool)
                centres = (k + np.flatnonzero(any_ & ~np.concatenate(([prev_any], any_[:-1])))
                           ).tolist()
                if label is not None:
                    on = label > 0.5
                    starts = np.flatnonzero(on & ~np.concatenate(([prev_on], on[:-1])))
                    centres = sorted(centres + (k + starts).tolist())
                    prev_on = bool(on[-1])
                plot.add(k, time, tr, centres)
                prev_any = bool(any_[-1])
            last_cb = tr.coll_bias[-1].copy()
            k += time.shape[0]
            if progress is not None:
                progress(k, max(k, rows_est))
    finally:
        if writer is not None:
            writer.close()
    return _result(path, params, layout, clock, k, flags, labels, sensor, last_cb, sensor_kind,
                   plot, out_dir, writer)


def _result(path, params, layout, clock, T, flags, labels, sensor, last_cb, sensor_kind, plot,
            out_dir, writer) -> dict:
    index, ftime, fmask = flags.arrays()
    eps = _episodes_sparse(index)
    t0 = clock.first
    set_time = sensor.set_time
    rec_set = sensor.set_record          # when Set applied and why (Section 4)

    def at(x):
        return None if x is None else float(t0 + x)

    result = {
        "scenario": path.name,
        "sensor": sensor_kind,
        "dt": params.dt,
        "samples": T,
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
            "set_reason": (None if rec_set["set_reason"] is None else rec_set["set_reason"]
                           + (f" (times from the first sample; the log starts at {t0:g} s)"
                              if t0 else "")),
            "coll_bias": np.asarray(last_cb).tolist(),
        },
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
    if writer is not None:
        result["trace_file"] = str(writer.path)
    if plot is not None:
        from vcs_fmu.plots import plot_replay_joints

        whole, zooms = plot.finish()
        result["plots"] = [str(p) for p in plot_replay_joints(
            whole, zooms, out_dir, markers=markers, title=path.name)]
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
# Whole-file reading (small logs, tests) and the CSV writer of earlier versions
# -------------------------------------------------------------------------------------


def read_trace(path: str | Path, time_column: str | None = None,
               measured_prefix: str | None = None, model_prefix: str | None = None,
               label_column: str | None = None, adapt_column: str | None = None,
               n_joints: int | None = None, tolerance: float = 0.05) -> RecordedTrace:
    """Read and check a whole log into memory (for small logs; ``replay`` streams).

    Parameters
    ----------
    path : path of the CSV or Parquet file.
    time_column : name of the time column (default: recognised).
    measured_prefix, model_prefix : column prefixes; the joint number (1-based,
        or 0-based if a ``...0`` column exists) is appended.
    label_column, adapt_column : optional column names.
    n_joints : expected number of joints (a different count is an error).
    tolerance : allowed deviation of each time step from the sampling period,
        as a fraction of it (default 5 %).
    """
    path = Path(path)
    opts = dict(time_column=time_column, measured_prefix=measured_prefix,
                model_prefix=model_prefix, label_column=label_column, adapt_column=adapt_column)
    header, layout, _rows = _open_log(path, opts, n_joints)
    clock = _Clock(path, tolerance)
    blocks = _with_dt(_blocks(path, header, layout, BLOCK_ROWS, fast=False), clock, path)
    parts = []
    for rows, block in blocks:
        clock.check(block[:, 0], rows)
        parts.append(block)
    data = np.concatenate(parts)
    n = len(layout.measured)
    col = 1 + 2 * n
    adapt = data[:, col] > 0.5 if layout.adapt else None
    col += 1 if layout.adapt else 0
    label = data[:, col] if layout.label else None
    return RecordedTrace(data[:, 0], data[:, 1:1 + n], data[:, 1 + n:1 + 2 * n], adapt, label,
                         clock.dt, (layout.measured, layout.model))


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
