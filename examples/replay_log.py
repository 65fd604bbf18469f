"""Replay a recorded log: the sensor on a controller's currents, without the robot.

A robot controller that logs its motor currents and the currents of its internal model
(Universal Robots' RTDE gives ``actual_current_*`` and ``target_current_*``) can be checked
against the sensor offline. Here the log is made from the synthetic robot of
:mod:`vcs_fmu.testing.synthetic` (eight cycles, a collision on joint 2 at 14.4 s, a
``label`` column marking it) and written as the CSV a controller would write; then
:func:`vcs_fmu.replay.replay` runs the sensor on it, as ``vcs replay run.csv --params
params.toml`` does, and writes ``result.json``, the trace and one plot per joint.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vcs_fmu import SensorParams
from vcs_fmu.replay import replay
from vcs_fmu.results import summary_lines
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision
from vcs_fmu.tracefile import write_signals_csv

ONSET_S = 14.4


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/examples/replay_log", help="output folder")
    args = parser.parse_args(argv)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)

    # 1. a log: time, measured_current_1..6, model_current_1..6, adapt_request, label
    trace = inject_collision(cyclic_currents(cycles=8, seed=1), ONSET_S, joints=(1,),
                             duration_s=0.2)
    label = (trace.time >= ONSET_S) & (trace.time < ONSET_S + 0.2)
    log = folder / "run.csv"
    write_signals_csv(log, trace.time, {
        "measured_current": trace.measured_current, "model_current": trace.model_current,
        "adapt_request": (trace.time >= 0.5).astype(float), "label": label.astype(float)})
    print(f"{log.name}: {len(trace.time)} rows, {log.stat().st_size / 1e6:.1f} MB")

    # 2. the sensor parameters (what params.toml would hold), 3. the replay
    params = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=2.0)
    result = replay(log, params, out_dir=folder / "replay", trace="none")
    for line in summary_lines(result):
        print(line)

    written = json.loads((folder / "replay" / "result.json").read_text())
    print("result.json: collisions " + json.dumps(
        [{k: c[k] for k in ("onset_time", "detected", "detection_delay", "axes_detected")}
         for c in written["collisions"]]))
    print("plots: " + ", ".join(sorted(p.name for p in (folder / "replay").glob("*.png"))))


if __name__ == "__main__":
    main()
