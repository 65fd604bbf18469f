"""Recorded logs of currents: their columns, readers, and the checks of their clock.

A log is a CSV file with a header row, or a Parquet file (by extension,
``.parquet`` / ``.pq``), with a time column and, per joint, a measured and a
model current column. Recognised without options (first match wins):

===========================  ========================  =====================
convention                   measured                  model
===========================  ========================  =====================
this project (1-based)       ``measured_current_1``    ``model_current_1``
FMI style (1-based)          ``measured_current[1]``   ``model_current[1]``
UR RTDE (0-based)            ``actual_current_0``      ``target_current_0``
===========================  ========================  =====================

The time column is ``time``, ``t`` or ``timestamp`` (RTDE), in s. Optional
columns: ``adapt_request`` (0/1) and a ground-truth label ``label`` or
``collision_label`` (1 while a real collision is in progress).

Bad input (an empty file, a missing column, a ragged row, a NaN or infinite
value, time that does not increase, sampling that is not uniform within
``tolerance``) stops with a message naming the file and the row or the column.
Rows are numbered as lines of the file (the header is row 1); in a Parquet
file, as data rows from 1.

A log is read in blocks (:func:`log_blocks`: pyarrow's streaming CSV reader,
Parquet row batches, or Python's ``csv`` module, which names the row and
column of the first problem); :class:`Clock` finds the sampling period (the
median time step of the first :data:`DT_ROWS` rows) and checks every step of
the file against it. When the fast CSV reader meets something it does not
accept (an empty field, a ragged row, text), it raises
:class:`FastReaderGaveUp` and the caller reads the file again with the exact
reader. :func:`read_trace` reads a whole (small) log into memory.
"""

from __future__ import annotations

import contextlib
import csv
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "BLOCK_ROWS",
    "CONVENTIONS",
    "CSV_READ_BYTES",
    "DT_ROWS",
    "LABEL_COLUMNS",
    "PARQUET_SUFFIXES",
    "TIME_COLUMNS",
    "Clock",
    "FastReaderGaveUp",
    "Layout",
    "RecordedTrace",
    "is_parquet",
    "log_blocks",
    "open_log",
    "read_trace",
    "with_dt",
]

TIME_COLUMNS = ("time", "t", "timestamp")
CONVENTIONS = (
    ("measured_current_{}", "model_current_{}", 1),
    ("measured_current[{}]", "model_current[{}]", 1),
    ("actual_current_{}", "target_current_{}", 0),
)
LABEL_COLUMNS = ("label", "collision_label")
#: Rows per block of a streamed read (memory per block: a few MB per joint).
BLOCK_ROWS = 32_768
#: Bytes of CSV text the fast reader parses at a time.
CSV_READ_BYTES = 1 << 20
#: The sampling period is the median step of this many first rows.
DT_ROWS = 10_000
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
class Layout:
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


def _find_layout(path: Path, header: list[str], time_column=None, measured_prefix=None,
            model_prefix=None, label_column=None, adapt_column=None,
            n_joints=None) -> Layout:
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
    return Layout(time_column, meas_cols, model_cols, adapt_column, label_column)


# -------------------------------------------------------------------------------------
# Readers: blocks of (first row number, float64 array rows x wanted)
# -------------------------------------------------------------------------------------


class FastReaderGaveUp(Exception):
    """The fast CSV reader met input it does not accept: read again with ``csv``."""


def is_parquet(path: Path) -> bool:
    return path.suffix.lower() in PARQUET_SUFFIXES


@contextlib.contextmanager
def _reading(path: Path):
    """What a CSV reader raises on a file that is not text, as a one-line error naming it."""
    try:
        yield
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file ({exc.reason} at byte "
                         f"{exc.start}): a CSV log is text") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: not a readable CSV file ({exc})") from None


def _csv_header(path: Path) -> list[str]:
    with path.open(newline="") as fh, _reading(path):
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
    """pyarrow's streaming reader, in blocks of ``block_rows`` rows (the last shorter).

    It parses :data:`CSV_READ_BYTES` at a time: larger reads are no faster
    and make the reader's memory grow with the length of the file.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    if len(set(header)) != len(header):
        raise FastReaderGaveUp   # duplicate names: the csv reader takes the first
    pending: list[np.ndarray] = []
    have = 0
    try:
        reader = pacsv.open_csv(
            path,
            read_options=pacsv.ReadOptions(column_names=header, skip_rows=1,
                                           block_size=CSV_READ_BYTES),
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
                    raise FastReaderGaveUp
                cols.append(arr.to_numpy(zero_copy_only=False))
            block = np.column_stack(cols)
            if not np.isfinite(block).all():
                raise FastReaderGaveUp
            pending.append(block)
            have += block.shape[0]
            while have >= block_rows:
                data = np.concatenate(pending) if len(pending) > 1 else pending[0]
                yield None, data[:block_rows]
                pending = [data[block_rows:]] if have > block_rows else []
                have -= block_rows
    except pa.ArrowInvalid:
        raise FastReaderGaveUp from None
    if have:
        yield None, np.concatenate(pending) if len(pending) > 1 else pending[0]


def _csv_blocks_exact(path: Path, header: list[str], wanted: list[str],
                      block_rows: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Python's csv module: every row checked, messages with row and column."""
    index = {}
    for k, h in enumerate(header):
        index.setdefault(h, k)
    cols = [index[name] for name in wanted]
    with path.open(newline="") as fh, _reading(path):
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
    import pyarrow as pa
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(path)
    names = pf.schema_arrow.names
    for name in wanted:
        if names.count(name) > 1:
            raise ValueError(f"{path}: column {name!r} appears {names.count(name)} times; "
                             f"a Parquet log needs one column of each name")
    first = 1
    batches = pf.iter_batches(batch_size=block_rows, columns=wanted)
    while True:
        try:
            batch = next(batches)
        except StopIteration:
            return
        except (pa.ArrowException, OSError) as exc:
            raise ValueError(f"{path}: cannot read rows from {first} on: "
                             f"{' '.join(str(exc).split())}") from None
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


class Clock:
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
                raise FastReaderGaveUp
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
                raise FastReaderGaveUp
            k = int(off[0])
            raise ValueError(f"{self.path}: row {self._row(rows_ext, k + 1)}: time step "
                             f"{float(steps[k]):.6g} s differs from the sampling period "
                             f"{dt:.6g} s by more than {100 * self.tolerance:g} % "
                             f"(non-uniform sampling)")
        self.last = float(time[-1])
        self.last_row = None if rows is None else rows[-1]


def with_dt(blocks, clock: Clock, path: Path):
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


def open_log(path: Path, read_options: dict, n_joints: int | None):
    """Header, :class:`Layout` and row count (upper bound for CSV) of a log.

    ``read_options``: ``time_column``, ``measured_prefix``, ``model_prefix``,
    ``label_column``, ``adapt_column`` (None: recognised).
    """
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected a log file")
    if is_parquet(path):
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
    return header, _find_layout(path, header, n_joints=n_joints, **read_options), rows


def log_blocks(path: Path, header: list[str], layout: Layout, block_rows: int, fast: bool):
    """Blocks (row numbers or None, float64 rows x ``layout.wanted``) of a log."""
    wanted = layout.wanted
    if is_parquet(path):
        return _parquet_blocks(path, wanted, block_rows)
    if fast:
        return _csv_blocks_fast(path, header, wanted, block_rows)
    return _csv_blocks_exact(path, header, wanted, block_rows)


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
    header, layout, _rows = open_log(path, opts, n_joints)
    clock = Clock(path, tolerance)
    blocks = with_dt(log_blocks(path, header, layout, BLOCK_ROWS, fast=False), clock, path)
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
