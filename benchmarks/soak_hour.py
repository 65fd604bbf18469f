"""An hour of a synthetic work cell through the C core: false alarms, margins, detection.

The trace is :func:`vcs_fmu.testing.synthetic.work_cell_currents` (6 joints, 1 kHz,
50 mA noise, random waits; ``--seed`` picks another cell). For the basic
sensor (alpha = 1, no adaptation request) and the adaptive one (request at the
start, three learning cycles) it prints the false alarms, the largest
|R| / S_coll over the tested samples, when Set applied, and the detection delay
of the same held collision (joints 2 and 3, 30 A/s up to 2 A, 0.4 s into the
transfer move) at minute 2 and at minute 60. The slow test
``tests/test_soak.py`` asserts on seed 7.

Usage: ``.venv/bin/python benchmarks/soak_hour.py [--seed 7] [--minutes 60]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from vcs_fmu.ccore import CSensor
from vcs_fmu.params import SensorParams
from vcs_fmu.testing.synthetic import inject_collision, work_cell_currents


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--minutes", type=float, default=60.0)
    args = ap.parse_args()
    trace = work_cell_currents(duration_s=60.0 * args.minutes, seed=args.seed)
    n = len(trace.time)
    print(f"work cell, seed {args.seed}: {args.minutes:g} min, cycle {trace.cycle_period_s:.2f} s "
          f"on average, {len(trace.cycle_starts_s)} cycles")
    base = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=trace.cycle_period_s)
    for name, params, adapt in (("basic", base.basic(), False), ("adaptive", base, True)):
        req = np.zeros(n, dtype=bool)
        req[5:] = adapt
        sensor = CSensor(params)
        out = sensor.run(trace.measured_current, trace.model_current, req)
        starts = np.flatnonzero(np.diff(np.concatenate(([0], out.collision_any.astype(int)))) == 1)
        ratio = np.where(out.joint_state != 1, np.abs(out.residue) / out.threshold, 0.0)
        k, j = np.unravel_index(int(ratio.argmax()), ratio.shape)
        print(f"{name}: {len(starts)} false alarms"
              + (f" (first at {starts[0] * params.dt:.1f} s)" if starts.size else "")
              + f"; largest |R|/S_coll {ratio.max():.3f} at {k * params.dt:.1f} s, joint {j + 1}"
              + (f"; {sensor.set_record['set_reason']}" if adapt else ""))
        for minute in (2.0, args.minutes):
            c = int(np.searchsorted(trace.cycle_starts_s, 60.0 * minute - 20.0)) - 1
            onset = float(trace.move_starts_s[c, 3]) + 0.4
            hit = inject_collision(trace, onset, joints=(1, 2), rise_a_per_s=30.0, peak_a=2.0)
            o = CSensor(params).run(hit.measured_current, hit.model_current, req)
            k0 = int(round(onset / params.dt))
            d = np.flatnonzero(o.collision_any[k0:k0 + 1000])
            print(f"  held collision at minute {minute:g} ({onset:.2f} s): "
                  + (f"detected after {d[0]} ms by joints "
                     f"{(np.flatnonzero(o.collision[k0 + d[0]]) + 1).tolist()}"
                     if d.size else "missed within 1 s"))


if __name__ == "__main__":
    main()
