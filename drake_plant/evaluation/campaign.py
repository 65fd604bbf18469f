"""``vcs campaign``: many variants of a scenario on Dask, scored for several detectors.

The file format is :mod:`drake_plant.evaluation.campaign_file`, the detectors
:mod:`drake_plant.evaluation.detectors`, the results on disk
:mod:`drake_plant.evaluation.campaign_store`; this module runs a case
(:func:`run_case`: a pure function of the campaign, its index and the seed:
the testbed records it once with no sensor in the loop and the reaction off,
then every detector replays the recording) and the whole campaign on Dask
(:func:`run_campaign`, ``vcs campaign``), writing results as cases finish;
``--resume`` runs only the cases with no rows. ``DIR/report.md`` is
:mod:`drake_plant.evaluation.campaign_report`.
"""

from __future__ import annotations

import sys
import time as wall
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from drake_plant.evaluation.campaign_file import Campaign, CampaignError, Factor, load_campaign
from drake_plant.evaluation.campaign_store import ROW_COLUMNS, ResultStore
from drake_plant.evaluation.detectors import (
    DETECTORS,
    Detector,
    register_detector,
    sensor_detector,
)
from drake_plant.evaluation.engine import Engine, log, tls_security
from vcs_fmu.outputs import OutputError
from vcs_fmu.progress import CasesProgress

__all__ = ["DETECTORS", "ROW_COLUMNS", "Campaign", "CampaignError", "Detector", "Factor",
           "ResultStore", "case_validity", "cli_campaign", "load_campaign", "register_detector",
           "run_campaign", "run_case", "sensor_detector"]


# -- one case ------------------------------------------------------------------------------
def _row(campaign: Campaign, k: int, sensor: str, **values: Any) -> dict[str, Any]:
    row = {c: None for c in ROW_COLUMNS}
    row.update(case=k, sensor=sensor)
    row.update(values)
    row.update(campaign.case_values(k))
    return row


def case_validity(rec, out: dict) -> dict[str, Any]:
    """The ``validity`` record of one detector's replay of a recording: the recording's
    testbed checks and this detector's learning check (:mod:`drake_plant.validity`)."""
    from drake_plant.validity import learning_check, validity_record

    checks = list(rec.meta.get("validity_checks", []))
    ad = out.get("adaptation") or {}
    names = rec.meta.get("joint_names") or [f"joint {i + 1}"
                                            for i in range(rec.measured_current.shape[1])]
    checks.append(learning_check(ad.get("requested", False), ad.get("set_time"),
                                 ad.get("coll_bias"), rec.measured_current,
                                 rec.meta.get("current_noise_a", 0.0), names,
                                 model_current=rec.model_current))
    return validity_record(checks)


def _outcome_row(campaign, k, sensor, out, rec, wall_s) -> dict[str, Any]:
    cols = out["collisions"]
    validity = out.get("validity") or case_validity(rec, out)
    delays = [c["detection_delay"] for c in cols if c["detected"]]
    forces = [c["force_at_detection_n"] for c in cols
              if c.get("force_at_detection_n") is not None]
    cov = out.get("coverage")
    return _row(campaign, k, sensor, status="ok", n_collisions=len(cols),
                detected=all(c["detected"] for c in cols) if cols else None,
                detection_delay=max(delays) if delays else None,
                force_at_detection=max(forces) if forces else None,
                false_alarms=len(out["false_alarms"]), simulated_s=rec.duration_s,
                wall_s=wall_s, valid=validity["valid"], validity=validity["verdict"],
                blind=max(j["neither"] for j in cov["joints"]) if cov else None,
                envelope_armed_s=cov["envelope_armed_s"] if cov else None)


def _error(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:2000]


def _cannot_write(out: Path, k: int | None, exc: OSError, kept: int) -> OutputError:
    """Writing a result failed (a full disk, a read-only folder): what is kept, what to do."""
    what = f"the results of case {k}" if k is not None else "cases.parquet"
    where = exc.filename or out
    return OutputError(f"{out}: cannot write {what} ({where}: {exc.strerror or exc}); "
                       f"the {kept} cases finished before are kept: make room or make the "
                       f"folder writable, then run again with --resume")


class CaseTimeout(RuntimeError):
    """A case ran longer than its campaign's ``case_timeout_s``."""


def run_case(campaign: Campaign, k: int) -> dict[str, Any]:
    """Record case ``k`` once and score every detector on it (a pure function of its arguments).

    Returns
    -------
    dict
        ``case``, ``rows`` (one per detector, :data:`ROW_COLUMNS` and the
        factor columns) and ``result`` (what ``cases/<case>/result.json``
        holds). An exception becomes rows with ``status = "error"``.
    """
    from drake_plant.evaluation.runs import record

    t0 = wall.perf_counter()
    values = campaign.case_values(k)
    result: dict[str, Any] = {"campaign": campaign.name, "case": k, "factors": values,
                              "seed": campaign.seed, "sensors": {}}
    limit = campaign.case_timeout_s

    def deadline(t_sim: float, duration: float) -> None:
        if wall.perf_counter() - t0 > limit:
            raise CaseTimeout(f"the case ran longer than case_timeout_s = {limit:g} s "
                              f"(at {t_sim:.2f} of {duration:.2f} s simulated)")

    try:
        sc = campaign.case_scenario(k)
        rec = record(sc) if limit is None else record(sc, progress=deadline, chunk_s=0.25)
    except Exception as exc:                 # noqa: BLE001 (an error row, not a lost campaign)
        msg = _error(exc)
        result.update(status="error", error=msg)
        rows = [_row(campaign, k, s, status="error", error=msg,
                     wall_s=wall.perf_counter() - t0) for s in campaign.sensors]
        return {"case": k, "rows": rows, "result": result}
    result.update(status="ok", error=None, scenario=sc.name, dt=rec.dt,
                  duration=rec.duration_s, events=rec.events, record_wall_s=rec.wall_s)
    outs = {}
    for s in campaign.sensors:
        try:
            outs[s] = DETECTORS[s].score(sc, rec, campaign)
        except Exception as exc:             # noqa: BLE001
            outs[s] = exc
    wall_s = wall.perf_counter() - t0
    rows = []
    for s, out in outs.items():
        if isinstance(out, BaseException):
            rows.append(_row(campaign, k, s, status="error", error=_error(out),
                             simulated_s=rec.duration_s, wall_s=wall_s))
            result["sensors"][s] = {"status": "error", "error": _error(out)}
        else:
            out = {**out, "validity": case_validity(rec, out)}
            rows.append(_outcome_row(campaign, k, s, out, rec, wall_s))
            result["sensors"][s] = {"status": "ok", **out}
    result["wall_s"] = wall_s
    return {"case": k, "rows": rows, "result": result}


# -- the whole campaign ----------------------------------------------------------------------
#: What a worker imports to run a case: imported by every worker at the cluster's start.
WORKER_MODULES = ("drake_plant.evaluation.campaign", "drake_plant.evaluation.runs",
                  "drake_plant.evaluation.tasks")


def _case_task(campaign: Campaign, k: int) -> dict[str, Any]:
    return run_case(campaign, k)


def run_campaign(campaign: Campaign | str | Path, out: str | Path, workers: int | None = None,
                 scheduler: str | None = None, resume: bool = False, serial: bool = False,
                 cases: Iterable[int] | None = None, quiet: bool = False,
                 on_case: Callable[[dict, Engine], None] | None = None,
                 report: bool = True, security=None,
                 dashboard_address: str = "127.0.0.1:0") -> dict[str, Any]:
    """Run a campaign (or the missing cases of one) and write its results and report.

    Parameters
    ----------
    campaign : Campaign or path
    out : path
        ``DIR``: ``cases.parquet``, ``cases/<case>/``, ``report.md``.
    workers, scheduler, serial
        Where the cases run (:class:`~drake_plant.evaluation.engine.Engine`).
    resume : bool
        Run only the cases ``DIR`` has no rows for.
    cases : iterable of int, optional
        Run only these cases (``--case K``).
    on_case : callable, optional
        ``on_case(case_result, engine)`` after each case is written (tests).
    security, dashboard_address
        TLS and the local dashboard's address (:class:`~drake_plant.evaluation.engine.Engine`).
    report : bool
        Write ``report.md`` at the end.

    Returns
    -------
    dict
        ``ran`` (cases run now), ``skipped`` (already done), ``failed``,
        ``rows`` (all rows on disk), ``wall_s``.

    Examples
    --------
    One case of ``scenarios/campaigns/tiny.toml`` (of four), in this process:

    >>> import tempfile
    >>> from drake_plant.evaluation.campaign import run_campaign
    >>> done = run_campaign("scenarios/campaigns/tiny.toml", tempfile.mkdtemp(), serial=True,
    ...                     cases=[0], quiet=True)
    >>> done["ran"], done["failed"]
    (1, 0)

    The whole campaign with its report: ``examples/small_campaign.py`` (the site's
    examples gallery).
    """
    if not isinstance(campaign, Campaign):
        campaign = load_campaign(campaign)
    out = Path(out)
    todo = list(range(campaign.n_cases)) if cases is None else list(cases)
    for k in todo:
        if not 0 <= k < campaign.n_cases:
            raise ValueError(f"--case: {k} is not a case of {campaign.path} "
                             f"(0 to {campaign.n_cases - 1})")
    store = ResultStore(out, campaign, resume=resume, single=cases is not None)
    done = store.done_cases() if resume else set()
    todo = [k for k in todo if k not in done]
    t0 = wall.perf_counter()
    failed = 0
    with Engine(workers=workers, scheduler=scheduler, serial=serial or not todo,
                security=security, dashboard_address=dashboard_address,
                warm_up=WORKER_MODULES) as engine:
        if not quiet:
            log(f"vcs campaign {campaign.name}: {campaign.n_cases} cases x "
                f"{len(campaign.sensors)} sensors ({', '.join(campaign.sensors)}), "
                f"{len(done)} already done, {len(todo)} to run {engine.describe()}")
            if engine.dashboard_link:
                log(f"  Dask dashboard: {engine.dashboard_link}")
        progress = CasesProgress(len(todo) + len(done), len(done), engine.running, quiet)
        for k in todo:
            engine.submit(f"case-{k}", _case_task, campaign, k, priority=-k)
        last_flush = wall.perf_counter()
        try:
            for key, res in engine.completed():
                k = int(key.split("-")[1])
                if isinstance(res, BaseException):   # the worker died too often, or cancel
                    msg = _error(res)
                    res = {"case": k, "result": {"campaign": campaign.name, "case": k,
                                                 "status": "error", "error": msg,
                                                 "factors": campaign.case_values(k)},
                           "rows": [_row(campaign, k, s, status="error", error=msg)
                                    for s in campaign.sensors]}
                bad = any(r["status"] != "ok" for r in res["rows"])
                failed += int(bad)
                try:
                    store.add(res)
                    store.write_scenario(k)
                    if wall.perf_counter() - last_flush > 10.0:
                        store.consolidate()
                        last_flush = wall.perf_counter()
                except OSError as exc:
                    raise _cannot_write(out, k, exc, len(store.done_cases())) from None
                if on_case is not None:
                    on_case(res, engine)
                progress.update(bad)
        finally:
            try:
                store.consolidate()
            except OSError as exc:
                if sys.exc_info()[0] is None:        # no error in flight: this is the one
                    raise _cannot_write(out, None, exc, len(store.done_cases())) from None
        engine.close(wait=False)             # the workers end while the report is written
    rows = store.read_rows()
    summary = {"ran": len(todo), "skipped": len(done), "failed": failed, "rows": rows,
               "wall_s": wall.perf_counter() - t0, "out": out}
    try:
        if report and cases is None:
            from drake_plant.evaluation import campaign_report

            summary["report"] = campaign_report.write_report(campaign, rows, out,
                                                             wall_s=summary["wall_s"])
    finally:
        engine.wait_closed()
    return summary


def cli_campaign(args) -> int:
    """Entry of ``vcs campaign CAMPAIGN.toml [--out DIR] [--scheduler ADDRESS] [--workers N]
    [--resume] [--case K]``."""
    campaign = load_campaign(args.campaign)
    out = Path(args.out) if args.out else Path("out") / campaign.name
    case = getattr(args, "case", None)
    if case is not None:
        res = run_campaign(campaign, out, serial=True, cases=[case], quiet=True)
        for r in res["rows"]:
            if r["case"] == case:
                print(_row_line(r))
        print(f"  {out / 'cases' / str(case) / 'result.json'}; as a scenario: "
              f"vcs simulate {out / 'cases' / str(case) / 'scenario.toml'}")
        return 0
    try:
        res = run_campaign(campaign, out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume,
                           security=tls_security(getattr(args, "tls", False),
                                                 getattr(args, "tls_ca_file", None),
                                                 getattr(args, "tls_cert", None),
                                                 getattr(args, "tls_key", None)),
                           dashboard_address=getattr(args, "dashboard", "127.0.0.1:0"))
    except KeyboardInterrupt:
        print(f"vcs campaign: interrupted; the finished cases are kept in {out / 'cases.parquet'}"
              f" (vcs campaign {args.campaign} --out {out} --resume runs the rest)",
              file=sys.stderr)
        return 130
    from drake_plant.evaluation import campaign_report

    for line in campaign_report.summary_lines(res["report"]):
        print(line)
    print(f"  ran {res['ran']} cases ({res['skipped']} already done, {res['failed']} failed) "
          f"in {res['wall_s'] / 60:.1f} min; report: {out / 'report.md'}")
    return 0


def _row_line(r: dict) -> str:
    if r["status"] != "ok":
        return f"case {r['case']} {r['sensor']}: error: {r['error']}"
    d = r["detection_delay"]
    return (f"case {r['case']} {r['sensor']}: {r['n_collisions']} collisions, "
            f"detected {r['detected']}, delay {'-' if d is None else f'{d * 1e3:.0f} ms'}, "
            f"{r['false_alarms']} false alarms")
