"""The sensor from Python, on the currents of a synthetic robot.

Eight cycles of a 6-joint program (:func:`vcs_fmu.testing.synthetic.cyclic_currents`:
a model 5 % off the robot, sensor noise, a lagging current loop), with a collision on
joint 2 at 14.4 s (:func:`~vcs_fmu.testing.synthetic.inject_collision`: for 0.3 s the
measured current rises at 60 A/s, the model current does not). The adaptation is requested at
0.5 s and the sensor learns its sensitivity over three cycles; then it runs the whole
trace at once (:meth:`~vcs_fmu.VirtualCollisionSensor.run`), and again one sample at a
time (:meth:`~vcs_fmu.VirtualCollisionSensor.step`).

The first figure is what the sensor sees on the joint that is hit: the residue against
the threshold, and where it flags a collision. The second is its coverage
(:class:`vcs_fmu.results.CoverageLog`, the ``coverage`` record of ``result.json``): per
joint, the share of the samples the paper's test checks (every motion state but moving),
the share the cycle envelope checks (once it has learned the program, moving included),
and the share neither checks.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vcs_fmu import SensorParams, VirtualCollisionSensor
from vcs_fmu.plots import subplots
from vcs_fmu.results import CoverageLog
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision

ONSET_S = 14.4
JOINT = 1                                   # 0-based: joint 2


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/examples/sensor_python",
                        help="folder of the figure")
    args = parser.parse_args(argv)

    trace = inject_collision(cyclic_currents(n_joints=6, cycles=8, seed=1), ONSET_S,
                             joints=(JOINT,), duration_s=0.3)
    params = SensorParams(n_joints=6, learning_cycles=3, cycle_period_s=trace.cycle_period_s)
    sensor = VirtualCollisionSensor(params)
    adapt = trace.time >= 0.5
    out = sensor.run(trace.measured_current, trace.model_current, adapt)

    flagged = np.flatnonzero(out.collision.any(axis=1))
    first = flagged[0]
    print(f"{len(trace.time)} samples of {params.n_joints} joints, dt = {params.dt} s")
    print(f"collision onset {ONSET_S:.3f} s; first flag at {trace.time[first]:.3f} s "
          f"({1000 * (trace.time[first] - ONSET_S):.0f} ms later) on joints "
          f"{(np.flatnonzero(out.collision[first]) + 1).tolist()}")
    before = flagged[trace.time[flagged] < ONSET_S]
    print(f"false alarm samples before the onset: {before.size}")
    print("learned coll_bias (A): " + ", ".join(f"{v:.3f}" for v in out.coll_bias[-1]))

    one_by_one = VirtualCollisionSensor(params)       # the same, one sample at a time
    flags = [one_by_one.step(m, d, a).collision_any
             for m, d, a in zip(trace.measured_current, trace.model_current, adapt,
                                strict=True)]
    print(f"step() sample by sample gives the same flags: "
          f"{np.array_equal(flags, out.collision_any)}")

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    fig, (whole, zoom) = subplots(2, 1, figsize=(8, 5.5), layout="constrained")
    for ax, (t0, t1) in ((whole, (0.0, trace.time[-1])), (zoom, (ONSET_S - 0.6, ONSET_S + 0.6))):
        k = (trace.time >= t0) & (trace.time <= t1)
        t = trace.time[k]
        ax.plot(t, np.abs(out.residue[k, JOINT]), lw=0.8, label="|residue| |R|")
        ax.plot(t, out.threshold[k, JOINT], lw=1.2, label="threshold S_coll")
        flag = out.collision[k, JOINT]
        ax.fill_between(t, 0, 1, where=flag, transform=ax.get_xaxis_transform(),
                        color="tab:red", alpha=0.25, lw=0, label="collision flagged")
        ax.axvline(ONSET_S, color="k", ls=":", lw=1, label="collision onset")
        ax.set_xlim(t0, t1)
        ax.set_ylabel("A")
    whole.set_title("joint 2: the whole run (learning in the first three cycles)")
    zoom.set_title("joint 2: the collision")
    zoom.set_xlabel("time (s)")
    whole.legend(loc="upper left", fontsize="small", ncols=2)
    fig.savefig(folder / "joint2.png", dpi=110)

    coverage = CoverageLog(params.n_joints, params.startup_hold_s)
    coverage.add(out.time, out.joint_state, out.input_fault, out.envelope_tested,
                 out.envelope_armed)
    joints = coverage.record()["joints"]
    print("tested by the paper's test / the envelope / neither (share of samples): "
          + ", ".join(f"joint {j['joint']} {j['paper']:.2f}/{j['envelope']:.2f}/"
                      f"{j['neither']:.2f}" for j in joints))
    fig, ax = subplots(figsize=(8, 3), layout="constrained")
    x = np.arange(1, params.n_joints + 1)
    for k, (key, label) in enumerate((("paper", "paper's test"), ("envelope", "cycle envelope"),
                                      ("neither", "neither"))):
        ax.bar(x + (k - 1) * 0.27, [j[key] for j in joints], width=0.27, label=label)
    ax.set(xlabel="joint", ylabel="share of the samples", ylim=(0, 1.05), xticks=x,
           title="coverage: which test checked each sample")
    ax.legend(loc="upper right", fontsize="small", ncols=3)
    fig.savefig(folder / "coverage.png", dpi=110)
    print(f"figures: {folder / 'joint2.png'}, {folder / 'coverage.png'}")


if __name__ == "__main__":
    main()
