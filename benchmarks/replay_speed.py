"""Wall time and peak memory of ``vcs replay`` on long logs (issue 13).

Writes synthetic 6-joint 1 kHz logs (default 10 min and 60 min: 600,000 and
3,600,000 rows, cyclic moves with a labelled collision every 5 min and
adaptation requested after 1 s) as CSV into a temporary folder, then runs
``vcs replay`` on each in a child process and reports its wall time and peak
resident memory (``ru_maxrss`` of that child, from ``os.wait4``). Goal of
issue 13 for 60 min: <= 60 s and <= 1.5 GB. Memory flat in log length
means the two peaks are about equal.

Usage: ``.venv/bin/python benchmarks/replay_speed.py [--minutes 10 60]
[--sensor c] [--trace parquet] [--no-plots] [--python-path DIR]``
(``--python-path`` runs another checkout's ``vcs_fmu``, for before/after).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vcs_fmu.replay import trace_columns  # noqa: F401 - fails early outside the venv
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision

BLOCK_S = 60.0


def write_log(path: Path, minutes: float, n_joints: int = 6) -> int:
    """A synthetic log of ``minutes`` at 1 kHz, written block by block; returns its rows."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = (["time"] + [f"measured_current_{j + 1}" for j in range(n_joints)]
             + [f"model_current_{j + 1}" for j in range(n_joints)]
             + ["adapt_request", "label"])
    blocks = int(round(minutes * 60.0 / BLOCK_S))
    rows = 0
    with path.open("wb") as fh:
        fh.write((",".join(names) + "\n").encode())
        writer = None
        for b in range(blocks):
            tr = cyclic_currents(n_joints=n_joints, cycles=int(BLOCK_S / 2.0), seed=b % 7)
            t_abs = tr.time + b * BLOCK_S
            label = np.zeros(tr.time.size)
            if b % 5 == 4:      # a collision in every fifth minute, 30 s into it
                tr = inject_collision(tr, 30.0, joints=(1,))
                label[(tr.time >= 30.0) & (tr.time < 30.2)] = 1.0
            cols = [t_abs] + [tr.measured_current[:, j] for j in range(n_joints)] \
                + [tr.model_current[:, j] for j in range(n_joints)] \
                + [(t_abs >= 1.0).astype(float), label]
            # currents as float32 values: ~9 significant digits in the CSV, as a logger writes
            table = pa.Table.from_arrays(
                [pa.array(c if k == 0 else c.astype(np.float32)) for k, c in enumerate(cols)],
                names=names)
            if writer is None:
                writer = pacsv.CSVWriter(fh, table.schema,
                                         write_options=pacsv.WriteOptions(include_header=False))
            writer.write_table(table)
            rows += tr.time.size
        writer.close()
    return rows


def _rss_mb(pid: int) -> float | None:
    """Resident memory of a running process (Linux /proc), MB; None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_replay(log: Path, out: Path, args) -> tuple[float, float, int, list[float]]:
    """Wall time (s), peak RSS (MB), exit status of one ``vcs replay`` child, and its
    resident memory sampled every 0.1 s while it ran (MB)."""
    cmd = [sys.executable, "-m", "vcs_cli", "replay", str(log), "--out", str(out)]
    if args.sensor:
        cmd += ["--sensor", args.sensor]
    if args.trace:
        cmd += ["--trace", args.trace]
    if args.no_plots:
        cmd.append("--no-plots")
    env = dict(os.environ)
    if args.python_path:
        env["PYTHONPATH"] = args.python_path
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            cwd=args.python_path or None)
    samples = []
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        rss = _rss_mb(proc.pid)
        if rss is not None:
            samples.append(rss)
        time.sleep(0.1)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        print(f"    replay failed ({proc.returncode}): {err.strip()[-300:]}")
    return wall, usage.ru_maxrss / 1024.0, proc.returncode, samples


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[10.0, 60.0],
                    help="log lengths, min")
    ap.add_argument("--sensor", default=None, help="--sensor of vcs replay (default its own)")
    ap.add_argument("--trace", default=None, help="--trace of vcs replay (default its own)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--python-path", default=None,
                    help="run vcs_fmu from this folder (another checkout)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="vcs-replay-bench-") as tmp:
        tmp = Path(tmp)
        print(f"vcs replay of synthetic 6-joint 1 kHz logs (sensor {args.sensor or 'default'}, "
              f"trace {args.trace or 'default'}, plots {'off' if args.no_plots else 'on'}"
              f"{', from ' + args.python_path if args.python_path else ''})")
        peaks = {}
        for minutes in args.minutes:
            log = tmp / f"log_{minutes:g}min.csv"
            t0 = time.perf_counter()
            rows = write_log(log, minutes)
            size = log.stat().st_size / 1e6
            print(f"  {minutes:g} min: {rows:,} rows, {size:,.0f} MB CSV "
                  f"(written in {time.perf_counter() - t0:.1f} s)")
            wall, peak, rc, rss = run_replay(log, tmp / f"out_{minutes:g}", args)
            outs = sorted((tmp / f"out_{minutes:g}").glob("trace.*"))
            tsize = sum(p.stat().st_size for p in outs) / 1e6
            peaks[minutes] = peak
            print(f"    replay: {wall:7.1f} s wall, {peak:8,.0f} MB peak memory, "
                  f"{rows / wall:10,.0f} rows/s, trace {tsize:,.0f} MB"
                  + ("" if rc == 0 else "  (FAILED)"))
            if len(rss) >= 8:
                # memory along the run: flat in log length means no growth from the
                # first to the last quarter (start-up and plotting aside)
                q = len(rss) // 4
                print("    resident memory by quarter of the run (largest in each, MB): "
                      + ", ".join(f"{max(rss[i * q:(i + 1) * q if i < 3 else None]):,.0f}"
                                  for i in range(4)))
            log.unlink()
        if 60.0 in peaks:
            print("  goal for 60 min: <= 60 s and <= 1,500 MB (see the 60 min row)")
        if len(peaks) >= 2:
            a, b = min(peaks), max(peaks)
            print(f"  peak memory {b:g} min / {a:g} min: {peaks[b] / peaks[a]:.2f} "
                  "(flat in log length: about 1)")


if __name__ == "__main__":
    main()
