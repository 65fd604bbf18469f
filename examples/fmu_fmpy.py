"""The sensor FMU in fmpy: build it, feed it a robot's currents, read its flags.

The sensor ships as a native FMI co-simulation FMU (a shared library and its model
description, no Python inside). :func:`fmu_build.build.build_fmu` packs it, as ``vcs build-fmu
--joints 6 --out VirtualCollisionSensor.fmu`` does; fmpy's ``simulate_fmu`` runs it like
any other FMU. The inputs are the two currents per joint (FMI 2 scalars
``measured_current[i]``, ``model_current[i]``), ``adapt_request`` and ``supervision_scale``;
here they come from the synthetic robot of :mod:`vcs_fmu.testing.synthetic`, with a
collision on joint 2 at 10.4 s. ``output_interval=0.001`` puts a communication point on
every sample of the sensor.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from fmu_build.build import build_fmu
from vcs_fmu.plots import subplots
from vcs_fmu.testing.synthetic import cyclic_currents, inject_collision

ONSET_S = 10.4


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/examples/fmu_fmpy", help="output folder")
    parser.add_argument("--fmi-version", choices=("2", "3"), default="2")
    args = parser.parse_args(argv)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)

    fmu = build_fmu(folder / "VirtualCollisionSensor.fmu", n_joints=6,
                    fmi_version=args.fmi_version)
    print(f"built {fmu.name} (FMI {args.fmi_version}.0, 6 joints, "
          f"{fmu.stat().st_size / 1e3:.0f} kB), validated by fmpy")

    trace = inject_collision(cyclic_currents(n_joints=6, cycles=6, seed=1), ONSET_S,
                             joints=(1,))
    # one structured array: a time column and one column per FMU input (FMI 2 names)
    names = [("time", float)]
    names += [(f"measured_current[{j}]", float) for j in range(1, 7)]
    names += [(f"model_current[{j}]", float) for j in range(1, 7)]
    names += [("adapt_request", bool), ("supervision_scale", float)]
    signals = np.zeros(len(trace.time), dtype=names)
    signals["time"] = trace.time
    for j in range(6):
        signals[f"measured_current[{j + 1}]"] = trace.measured_current[:, j]
        signals[f"model_current[{j + 1}]"] = trace.model_current[:, j]
    signals["adapt_request"] = trace.time >= 0.5
    signals["supervision_scale"] = 1.0

    result = simulate_fmu(
        str(fmu), start_values={"learning_cycles": 3, "cycle_period_s": 2.0},
        input=signals, output_interval=0.001, stop_time=float(trace.time[-1]),
        output=["collision_any", "collision[2]", "threshold[2]", "residue[2]"])
    first = result["time"][np.argmax(result["collision_any"])]
    print(f"{len(result)} communication points; first collision flag at {first:.3f} s "
          f"(collision onset {ONSET_S:.3f} s)")

    fig, ax = subplots(figsize=(8, 3.2), layout="constrained")
    t = result["time"]
    k = (t >= ONSET_S - 1.5) & (t <= ONSET_S + 0.3)
    ax.plot(t[k], np.abs(result["residue[2]"][k]), lw=0.8, label="|residue[2]|")
    ax.plot(t[k], result["threshold[2]"][k], lw=1.2, label="threshold[2]")
    ax.fill_between(t[k], 0, 1, where=result["collision[2]"][k],
                    transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.25,
                    lw=0, label="collision[2]")
    ax.axvline(ONSET_S, color="k", ls=":", lw=1, label="collision onset")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("A")
    ax.set_title("the FMU's outputs for joint 2, read by fmpy")
    ax.legend(loc="upper left", fontsize="small")
    fig.savefig(folder / "fmu_joint2.png", dpi=110)


if __name__ == "__main__":
    main()
