"""A first simulation: a scenario of the testbed with the sensor in the loop.

:func:`drake_plant.simulate.simulate_scenario` is what ``vcs simulate`` calls:
``scenarios/quick_box.toml`` is a 4-axis arm that learns its sensitivity in one cycle and
hits a 15 kg cardboard box in cycle 2; the arm stops when the sensor flags the collision.
It writes ``result.json``, ``trace.csv``, one figure per joint (the residue against the
threshold, the joint states as bands, a zoom on the collision) and the contact force.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from drake_plant.simulate import simulate_scenario
from vcs_fmu.results import summary_lines

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "quick_box.toml"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/examples/first_simulation",
                        help="output folder")
    parser.add_argument("--sensor", choices=("c", "python", "fmu"), default="c")
    args = parser.parse_args(argv)

    result, run, testbed = simulate_scenario(SCENARIO, sensor=args.sensor, out_dir=args.out)
    for line in summary_lines(result):
        print(line)
    print("wrote: " + ", ".join(sorted(p.name for p in Path(args.out).iterdir()
                                         if not p.name.startswith("."))))


if __name__ == "__main__":
    main()
