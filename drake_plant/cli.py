"""The testbed's sub-commands: ``vcs simulate``, ``vcs evaluate``, ``vcs campaign``
(registered by :mod:`vcs_cli`)."""

from __future__ import annotations

from vcs_fmu.cli import lazy_command

__all__ = ["register_evaluation", "register_simulate"]


def register_simulate(sub) -> None:
    """Add ``vcs simulate`` to the ``vcs`` sub-parsers."""
    p = sub.add_parser("simulate", help="simulate a scenario with the sensor in the loop")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--sensor", choices=["python", "c", "fmu"], default=None,
                   help="python: the reference; c: the C core (ctypes); fmu: the FMU (fmpy) "
                        "(default: c, built with the package; the same results)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default out/<scenario name>)")
    p.add_argument("--html", action="store_true", help="also write a Meshcat replay page")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(run=lazy_command("drake_plant.simulate", "cli_simulate"))


def register_evaluation(sub) -> None:
    """Add ``vcs evaluate`` and ``vcs campaign`` to the ``vcs`` sub-parsers."""
    p = sub.add_parser("evaluate", help="run a folder of scenarios and write a report")
    p.add_argument("folder", help="folder of scenario files (the paper's: scenarios/paper)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder: one result per run, report.md (default out/report)")
    p.add_argument("--sensor", choices=["python", "c", "fmu"], default="python",
                   help="sensor of the in-loop runs: python, the reference; c, the C core; "
                        "fmu, the FMU (fmpy); replays run the reference for python, else "
                        "the C core (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local Dask cluster (default: one per core)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running Dask scheduler (tcp://host:8786)")
    p.set_defaults(run=lazy_command("drake_plant.evaluation.evaluate", "cli_evaluate"))

    p = sub.add_parser("campaign", help="run many variants of a scenario on Dask and score them")
    p.add_argument("campaign", help="campaign file (TOML)")
    p.add_argument("--out", default=None, help="output folder (default out/<campaign name>)")
    p.add_argument("--scheduler", default=None,
                   help="address of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--resume", action="store_true",
                   help="run only the cases the output folder has no results for")
    p.add_argument("--case", type=int, default=None,
                   help="run case K alone, in this process (rerun a worst case)")
    p.add_argument("--tls", action="store_true",
                   help="local cluster: encrypt and authenticate every connection with "
                        "temporary certificates only this process holds")
    p.add_argument("--tls-ca-file", default=None, metavar="FILE",
                   help="TLS: the certificate authority of a tls:// scheduler")
    p.add_argument("--tls-cert", default=None, metavar="FILE",
                   help="TLS: this client's certificate (or certificate and key)")
    p.add_argument("--tls-key", default=None, metavar="FILE", help="TLS: this client's key")
    p.add_argument("--dashboard", default="127.0.0.1:0", metavar="ADDRESS",
                   help="local cluster: where the Dask dashboard listens (default: this "
                        "machine only, a free port; ':8787' serves every interface)")
    p.set_defaults(run=lazy_command("drake_plant.evaluation.campaign", "cli_campaign"))
