"""A small campaign: four variants of a scenario, scored for two sensors.

``scenarios/campaigns/tiny.toml`` varies the box's mass (10 and 15 kg) and the drives'
noise seed of ``scenarios/quick_box.toml`` on a grid: four cases, each recorded once on
the testbed and replayed through the basic and the adaptive sensor.
:func:`drake_plant.evaluation.campaign.run_campaign` is what ``vcs campaign`` calls; here
the cases run one after the other in this process (``serial=True``), where ``vcs
campaign`` spreads them over a Dask cluster. It writes ``cases.parquet`` (one row per case
and sensor), ``report.md`` with the probability of detection and its exact 95 % bound, and
the report's figures.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pyarrow.parquet as pq

from drake_plant.evaluation.campaign import run_campaign

CAMPAIGN = Path(__file__).resolve().parents[1] / "scenarios" / "campaigns" / "tiny.toml"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/examples/small_campaign", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)

    done = run_campaign(CAMPAIGN, out, serial=True, quiet=True)
    print(f"{done['ran']} cases run, {done['failed']} failed")
    rows = pq.read_table(out / "cases.parquet").to_pylist()
    print(f"{'case':>4} {'sensor':>8} {'box kg':>6} {'seed':>4} {'detected':>8} {'delay':>7}")
    for r in sorted(rows, key=lambda r: (r["case"], r["sensor"])):
        delay = "-" if r["detection_delay"] is None else f"{1000 * r['detection_delay']:.0f} ms"
        print(f"{r['case']:>4} {r['sensor']:>8} {r['obstacles.cardboard_box.mass_kg']:>6} "
              f"{r['drives.seed']:>4} {str(r['detected']):>8} {delay:>7}")
    report = (out / "report.md").read_text().splitlines()
    start = report.index("## Probability of detection and false alarms")
    print("\n".join(line for line in report[start:start + 7] if line.startswith("|")))


if __name__ == "__main__":
    main()
