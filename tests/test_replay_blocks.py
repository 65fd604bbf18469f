"""A replay in many blocks writes what a replay in one block writes; the threads of the
pipeline (reading ahead, writing behind) keep the order of the blocks and hand their
errors to the caller."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from vcs_fmu import SensorParams
from vcs_fmu.logs import open_log
from vcs_fmu.pipeline import BackgroundWriter, prefetch
from vcs_fmu.replay import replay
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
from vcs_fmu.tracefile import write_signals_csv

PARAMS = SensorParams(learning_cycles=3, cycle_period_s=2.0)


@pytest.fixture(scope="module")
def log_csv(tmp_path_factory):
    """30 s, 6 joints, a labelled collision at 21.3 s, adaptation requested at 0.5 s."""
    tr = inject_collision(cyclic_currents(cycles=15, seed=5), 21.3, joints=(1,))
    label = (tr.time >= 21.3) & (tr.time < 21.5)
    path = tmp_path_factory.mktemp("blocks") / "log.csv"
    write_signals_csv(path, tr.time, {"measured_current": tr.measured_current,
                                    "model_current": tr.model_current,
                                    "adapt_request": (tr.time >= 0.5).astype(float),
                                    "label": label.astype(float)})
    return path


def _replay(log, out, block_rows, trace):
    result = replay(log, PARAMS, out, plots=True, trace=trace, block_rows=block_rows)
    written = json.loads((out / "result.json").read_text())
    assert written["samples"] == 30_000
    return {k: v for k, v in written.items() if k not in ("plots", "trace_file")}, result


@pytest.mark.parametrize("trace", ["csv", "parquet"])
def test_replay_in_many_blocks_writes_the_files_of_a_replay_in_one(log_csv, tmp_path, trace):
    # 4096 rows: the sensor, the trace, the flags, the label runs and the plot buckets
    # all cross 7 block boundaries; 1 << 20: the whole log is one block
    many, many_raw = _replay(log_csv, tmp_path / "many", 4096, trace)
    one, _ = _replay(log_csv, tmp_path / "one", 1 << 20, trace)
    assert many == one
    assert many["collisions"][0]["detected"] and many["adaptation"]["set_time"] is not None
    name = f"trace.{trace}"
    if trace == "csv":
        assert (tmp_path / "many" / name).read_bytes() == (tmp_path / "one" / name).read_bytes()
    else:
        import pyarrow.parquet as pq

        a, b = (pq.read_table(tmp_path / d / name) for d in ("many", "one"))
        assert a.num_rows == 30_000 and a.equals(b)
    assert len(many_raw["plots"]) == 6
    for j in range(1, 7):
        png = f"joint{j}.png"
        assert (tmp_path / "many" / png).read_bytes() == (tmp_path / "one" / png).read_bytes()


def test_the_fast_csv_reader_gives_blocks_of_the_rows_asked_for(log_csv):
    from vcs_fmu.logs import log_blocks

    header, layout, _rows = open_log(log_csv, {}, None)
    blocks = [b for _r, b in log_blocks(log_csv, header, layout, 7000, fast=True)]
    assert [b.shape[0] for b in blocks] == [7000] * 4 + [2000]
    exact = [b for _r, b in log_blocks(log_csv, header, layout, 7000, fast=False)]
    np.testing.assert_array_equal(np.concatenate(blocks), np.concatenate(exact))


def test_prefetch_gives_every_item_in_order_and_raises_where_the_source_failed():
    def source():
        yield from range(5)
        raise ValueError("row 6: bad")

    got = []
    with pytest.raises(ValueError, match="row 6: bad"):
        for x in prefetch(source(), depth=2):
            got.append(x)
    assert got == [0, 1, 2, 3, 4]


def test_prefetch_closed_early_stops_its_thread_and_closes_the_source():
    closed = threading.Event()

    def source():
        try:
            yield from range(1_000_000)
        finally:
            closed.set()

    before = threading.active_count()
    gen = prefetch(source(), depth=2)
    assert [next(gen) for _ in range(3)] == [0, 1, 2]
    gen.close()
    assert closed.is_set()
    assert threading.active_count() == before


def test_background_writer_writes_in_order_and_raises_a_failed_write_in_the_caller():
    written, done = [], []

    def write(x):
        if x == 3:
            raise OSError("disk full")
        written.append(x)

    w = BackgroundWriter(write, depth=2)
    with pytest.raises(OSError, match="disk full"):
        for x in range(10):
            w.submit(x, done=lambda x=x: done.append(x))
        w.close()
    w.close()
    assert written == [0, 1, 2]             # nothing after the failed write
    assert sorted(done) == list(range(len(done))) and 3 in done   # every done ran
