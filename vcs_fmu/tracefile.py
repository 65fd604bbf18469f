"""Trace files: every signal of a run as named columns, CSV or Parquet, block by block.

One writer for ``vcs simulate`` (``trace.csv``, ``%.7g``), ``vcs replay``
(``trace.csv`` or ``trace.parquet``, each value as the shortest text that reads
back to the same float) and the logs tests write (:func:`write_signals_csv`).

A CSV file has a header line of the column names, then one line per sample.
With a ``float_format`` (printf style, e.g. ``"%.7g"``) every value is written
with it, the file that ``numpy.savetxt(path, data, fmt=float_format,
delimiter=",", header=..., comments="")`` writes, byte for byte, made by one
``%`` formatting per block of rows (no Python loop per value). Without one,
pyarrow's CSV writer writes each column in its type.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "TraceWriter",
    "signal_columns",
    "write_csv",
    "write_signals_csv",
]

#: Column types of a typed trace (pyarrow writer): float64, 0/1 flags, enumeration codes.
KINDS = ("float", "bool", "enum")


class TraceWriter:
    """A trace file, written block after block.

    Parameters
    ----------
    path : path
        The file (created or replaced).
    names : sequence of str
        Column names, in order.
    kind : {"csv", "parquet"}
    float_format : str, optional
        CSV only: printf format of every value (all columns as floats). Without
        it, each column is written in its type (``types``).
    types : sequence of {"float", "bool", "enum"}, optional
        Per column (default all float): float64, uint8 or int8 (pyarrow writer).
    rows_per_block : int
        Rows formatted at once by :meth:`write_rows` with a ``float_format``.
    """

    def __init__(self, path: str | Path, names: Sequence[str], kind: str = "csv",
                 float_format: str | None = None, types: Sequence[str] | None = None,
                 rows_per_block: int = 4096) -> None:
        if kind not in ("csv", "parquet"):
            raise ValueError(f"trace file kind: must be csv or parquet, got {kind!r}")
        if float_format is not None and kind != "csv":
            raise ValueError("float_format: CSV only")
        self.path = Path(path)
        self.names = list(names)
        self.kind = kind
        self.float_format = float_format
        self.rows_per_block = rows_per_block
        self._w = None
        self._fh = None
        if float_format is not None:
            self._row = ",".join([float_format] * len(self.names)) + "\n"
            self._fh = open(self.path, "w", newline="")    # noqa: SIM115 - closed in close()
            self._fh.write(",".join(self.names) + "\n")
            return
        import pyarrow as pa

        arrow = {"float": pa.float64(), "bool": pa.uint8(), "enum": pa.int8()}
        types = ["float"] * len(self.names) if types is None else list(types)
        self.schema = pa.schema([pa.field(n, arrow[t])
                                 for n, t in zip(self.names, types, strict=True)])
        if kind == "parquet":
            import pyarrow.parquet as pq

            # no dictionary pages: 5 x faster to write noisy floats, and smaller with zstd
            self._w = pq.ParquetWriter(self.path, self.schema, compression="zstd",
                                       use_dictionary=False)
        else:
            import pyarrow.csv as pacsv

            self._fh = self.path.open("wb")
            self._fh.write((",".join(self.names) + "\n").encode())
            self._w = pacsv.CSVWriter(self._fh, self.schema,
                                      write_options=pacsv.WriteOptions(include_header=False))

    def write_rows(self, data: np.ndarray) -> None:
        """Append the rows of ``data`` (T, columns)."""
        if self.float_format is None:
            data = np.asarray(data)
            self.write_columns([data[:, k] for k in range(data.shape[1])])
            return
        data = np.asarray(data, dtype=float)
        for a in range(0, data.shape[0], self.rows_per_block):
            block = data[a:a + self.rows_per_block]
            self._fh.write((self._row * block.shape[0]) % tuple(block.ravel().tolist()))

    def write_columns(self, columns: Sequence[np.ndarray]) -> None:
        """Append a block given column by column (each (T,), in the order of ``names``)."""
        if self.float_format is not None:
            self.write_rows(np.column_stack(columns))
            return
        import pyarrow as pa

        arrays = [pa.array(np.ascontiguousarray(c).astype(f.type.to_pandas_dtype(), copy=False))
                  for c, f in zip(columns, self.schema, strict=True)]
        self._w.write_table(pa.Table.from_arrays(arrays, schema=self.schema))

    def close(self) -> None:
        """Finish the file."""
        if self._w is not None:
            self._w.close()
            self._w = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_csv(path: str | Path, names: Sequence[str], data: np.ndarray,
              float_format: str = "%.7g", rows_per_block: int = 4096) -> Path:
    """``names`` as the header line, then the rows of ``data`` (T, m) in ``float_format``."""
    with TraceWriter(path, names, float_format=float_format,
                     rows_per_block=rows_per_block) as w:
        w.write_rows(data)
    return w.path


def signal_columns(time, signals: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Names and data of ``time`` and ``signals`` as columns: a per-joint signal
    (T, n) becomes ``name_1`` to ``name_n``, a (T,) one a single column."""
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
    return names, np.hstack(cols)


def write_signals_csv(path: str | Path, time, signals: dict[str, np.ndarray],
                      float_format: str = "%.9g") -> Path:
    """Write ``time`` and every signal as columns (:func:`signal_columns`) to a CSV file."""
    names, data = signal_columns(time, signals)
    return write_csv(path, names, data, float_format)
