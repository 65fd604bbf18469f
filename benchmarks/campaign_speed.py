"""Wall time of a campaign on 1 and on 2 workers, and where a worker's time goes.

Runs a campaign with ``workers=1`` (in this process: no cluster) and then
``workers=2`` (a Dask ``LocalCluster``), each in a child process calling
:func:`drake_plant.evaluation.campaign.run_campaign`, and reports for each:

- the child's wall time and the campaign's own (``run_campaign`` ``wall_s``);
- the start-up of the cluster (``LocalCluster`` + client: worker processes
  spawned) and each worker's wait from its process start to its first case
  (Dask's worker start, the first import of pydrake and drake_plant);
- the split of a worker's time per case: set-up of the testbed (arm file,
  reference inverse kinematics, regulator design, diagram), the recording's
  simulation loop, each detector's replay, the rest of ``run_case``;
- what travels back per case (pickled size) and how long it takes to reach the
  client, and the client's writing (part file and ``result.json``,
  ``scenario.toml``, ``cases.parquet`` consolidation, the report);
- the workers' busy share of the run and the straggler tail (the last case's
  end minus the other worker's last end);
- the cold import of ``drake_plant.evaluation.runs`` in a fresh interpreter.

The default campaign is ``scenarios/campaigns/quick_box_200.toml`` as a grid
of 24 short cases (approach speed 0.3 / 0.5 / 0.7 m/s, box 5 / 15 kg, drive
noise seeds 1-4: cases of uneven length), written to a temporary file; a path
on the command line runs that campaign instead. ``--before DIR`` runs the same
with another checkout's code (``PYTHONPATH=DIR``) first, in the same run, and
prints the ratios. Threads: ``OPENBLAS_NUM_THREADS=1`` and
``OMP_NUM_THREADS=1`` in the children, as for every benchmark here.

The CPU time of each child and the workers it reaped is printed too: on a shared
machine the wall times swing with the other load, the CPU times much less; twice the
1-worker CPU over the 2-worker CPU bounds the speed-up two free cores could give.

Usage::

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/campaign_speed.py \\
        [CAMPAIGN.toml] [--workers 1 2] [--before DIR] [--repeat N] [--json FILE]

The instrumentation wraps functions from outside (the case task, the
recording's steps, the detectors, the result store), so it measures any
checkout without changing it.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent

#: The default campaign: quick_box_200's scenario and detectors as a 24-case grid.
CAMPAIGN_24 = """\
# 24 short cases for benchmarks/campaign_speed.py: quick_box_200's scenario and
# detectors as a grid (3 speeds x 2 masses x 4 noise seeds).
[campaign]
name = "speed_24"
scenario = "{scenario}"
sensors = ["adaptive", "basic", "observer"]
method = "grid"
seed = 12

[[factors]]
key = "program.moves.left to right.speed_m_s"
values = [0.3, 0.5, 0.7]

[[factors]]
key = "obstacles.cardboard_box.mass_kg"
values = [5.0, 15.0]

[[factors]]
key = "drives.seed"
values = [1, 2, 3, 4]
"""


# -- worker side: the case task, timed ---------------------------------------------------------
_SPLIT: dict[str, float] = {}
_PATCHED: list[bool] = []


def _timed(fn, name):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            _SPLIT[name] = _SPLIT.get(name, 0.0) + time.perf_counter() - t0
    wrapper.__wrapped__ = fn
    return wrapper


def _patch_worker() -> None:
    """Wrap the steps of a case in this process (once)."""
    if _PATCHED:
        return
    import dataclasses

    from drake_plant import testbed
    from drake_plant.evaluation import detectors, runs

    for name, key in (("load_arm", "setup_arm_file_s"), ("build_testbed", "setup_testbed_s"),
                      ("advance", "simulate_loop_s")):
        setattr(runs, name, _timed(getattr(runs, name), key))
    for name, key in (("cycle_reference", "setup_reference_ik_s"),
                      ("design_all", "setup_regulator_design_s"),
                      ("add_cell", "setup_plant_s")):
        setattr(testbed, name, _timed(getattr(testbed, name), key))
    for name, det in list(detectors.DETECTORS.items()):
        detectors.DETECTORS[name] = dataclasses.replace(
            det, score=_timed(det.score, f"replay_{name}_s"))
    _PATCHED.append(True)


def _process_start() -> float:
    """This process's start, s since the epoch (Linux)."""
    try:
        with open("/proc/self/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/stat") as fh:
            boot = next(int(line.split()[1]) for line in fh if line.startswith("btime"))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, StopIteration):
        return float("nan")


def _threads() -> int:
    try:
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith("Threads:"))
    except (OSError, StopIteration):
        return -1


def timed_case_task(campaign, k):
    """``run_case(campaign, k)`` with the time of each of its steps under ``"bench"``."""
    start = time.time()
    first = not _PATCHED
    _patch_worker()
    from drake_plant.evaluation.campaign import run_case

    _SPLIT.clear()
    t0 = time.perf_counter()
    res = run_case(campaign, k)
    case_s = time.perf_counter() - t0
    res = dict(res)
    res["bench"] = {"pid": os.getpid(), "start": start, "end": time.time(), "case_s": case_s,
                    "first": first, "process_start": _process_start(), "threads": _threads(),
                    "env": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS",
                                                           "OPENBLAS_NUM_THREADS",
                                                           "MKL_NUM_THREADS")},
                    **_SPLIT}
    return res


# -- the child: one campaign run, timed --------------------------------------------------------
def child(campaign_path: str, out: str, workers: int) -> dict:
    t_child = time.perf_counter()
    import campaign_speed as me  # by reference: the workers import it from HERE

    from drake_plant.evaluation import campaign as C
    from drake_plant.evaluation import campaign_report as R
    from drake_plant.evaluation import campaign_store as S

    t_import = time.perf_counter() - t_child
    client: dict[str, list] = {"add_s": [], "scenario_s": [], "consolidate_s": [],
                               "transfer_s": [], "size_b": [], "bench": []}
    cluster: dict[str, float] = {}

    orig_add, orig_scn, orig_cons = S.ResultStore.add, S.ResultStore.write_scenario, \
        S.ResultStore.consolidate

    def add(self, case):
        received = time.time()
        bench = case.pop("bench", None)
        if bench is not None:
            client["transfer_s"].append(received - bench["end"])
            client["bench"].append(bench)
        client["size_b"].append(len(pickle.dumps(case)))
        t0 = time.perf_counter()
        try:
            return orig_add(self, case)
        finally:
            client["add_s"].append(time.perf_counter() - t0)

    def write_scenario(self, k):
        t0 = time.perf_counter()
        try:
            return orig_scn(self, k)
        finally:
            client["scenario_s"].append(time.perf_counter() - t0)

    def consolidate(self):
        t0 = time.perf_counter()
        try:
            return orig_cons(self)
        finally:
            client["consolidate_s"].append(time.perf_counter() - t0)

    S.ResultStore.add, S.ResultStore.write_scenario, S.ResultStore.consolidate = \
        add, write_scenario, consolidate

    class TimedEngine(C.Engine):
        def __enter__(self):
            t0 = time.perf_counter()
            out = super().__enter__()
            cluster["start_s"] = time.perf_counter() - t0
            cluster["ready"] = time.time()
            cluster["warm_up_s"] = max(getattr(self, "warm_up_s", {}).values(), default=None)
            return out

        def close(self, *args, **kwargs):
            if hasattr(C.Engine, "_close"):       # the work is in _close (maybe a thread)
                return super().close(*args, **kwargs)
            t0 = time.perf_counter()
            try:
                return super().close(*args, **kwargs)
            finally:
                cluster["close_s"] = cluster.get("close_s", 0.0) + time.perf_counter() - t0

        def _close(self):
            t0 = time.perf_counter()
            try:
                return super()._close()
            finally:
                cluster["close_s"] = cluster.get("close_s", 0.0) + time.perf_counter() - t0

    C.Engine = TimedEngine
    C._case_task = me.timed_case_task
    orig_report = R.write_report
    report_s = []

    def write_report(*a, **kw):
        t0 = time.perf_counter()
        try:
            return orig_report(*a, **kw)
        finally:
            report_s.append(time.perf_counter() - t0)

    R.write_report = write_report
    t_run = time.perf_counter()
    res = C.run_campaign(campaign_path, out, workers=workers, quiet=True)
    run_s = time.perf_counter() - t_run
    rows_ok = sum(r["status"] == "ok" for r in res["rows"])
    errors = [r["error"] for r in res["rows"] if r["status"] != "ok"]
    return {"first_error": errors[0] if errors else None, "workers": workers,
            "campaign_wall_s": res["wall_s"], "run_s": run_s, "rows": len(res["rows"]),
            "rows_ok": rows_ok, "import_s": t_import, "cluster": cluster,
            "report_s": sum(report_s), "client": client,
            "child_s": time.perf_counter() - t_child}


# -- the parent ----------------------------------------------------------------------------------
def _env(code: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(code), str(HERE)])
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def cold_import_s(code: Path) -> float:
    """Wall time of ``import drake_plant.evaluation.runs`` in a fresh interpreter."""
    cmd = [sys.executable, "-c", "import time; t = time.perf_counter(); "
           "import drake_plant.evaluation.runs, drake_plant.evaluation.campaign; "
           "print(time.perf_counter() - t)"]
    out = subprocess.run(cmd, env=_env(code), check=True, capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def run_child(code: Path, campaign: Path, workers: int, tmp: Path, tag: str) -> dict:
    out = tmp / f"out-{tag}-w{workers}"
    result = tmp / f"res-{tag}-w{workers}.json"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(campaign),
           "--out", str(out), "--workers", str(workers), "--json", str(result)]
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, env=_env(code), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"campaign_speed: the {tag} run with {workers} workers failed")
    data = json.loads(result.read_text())
    data["process_s"] = wall
    # CPU of the child and every process it reaped (the workers): what a loaded machine
    # does not change much, unlike the wall time
    data["cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    data["code"] = str(code)
    return data


def _mean(xs):
    xs = list(xs)
    return sum(xs) / len(xs) if xs else float("nan")


def summarise(d: dict) -> dict:
    """The numbers of one run, from what its child measured."""
    benches = d["client"]["bench"]
    keys = sorted({k for b in benches for k in b
                   if k.endswith("_s") and k != "case_s"})
    split = {k: _mean(b.get(k, 0.0) for b in benches) for k in keys}
    case_s = _mean(b["case_s"] for b in benches)
    setup_parts = ("setup_arm_file_s", "setup_testbed_s")
    split["setup_total_s"] = sum(split.get(k, 0.0) for k in setup_parts)
    split["replay_total_s"] = sum(v for k, v in split.items()
                                  if k.startswith("replay_"))
    split["rest_s"] = case_s - split["setup_total_s"] - split.get("simulate_loop_s", 0.0) \
        - split["replay_total_s"]
    by_pid: dict[int, list] = {}
    for b in benches:
        by_pid.setdefault(b["pid"], []).append(b)
    ready = d["cluster"].get("ready")
    workers = {}
    for pid, bs in by_pid.items():
        first = min(b["start"] for b in bs)
        workers[pid] = {"cases": len(bs), "busy_s": sum(b["case_s"] for b in bs),
                        "process_to_first_case_s": first - bs[0]["process_start"],
                        "ready_to_first_case_s": (first - ready) if ready else None,
                        "last_end": max(b["end"] for b in bs), "threads": bs[0]["threads"],
                        "env": bs[0]["env"]}
    ends = sorted(w["last_end"] for w in workers.values())
    span0 = ready if ready else min(b["start"] for b in benches)
    span = max(ends) - span0
    c = d["client"]
    return {"first_error": d.get("first_error"), "workers": d["workers"],
            "process_s": d["process_s"], "cpu_s": d["cpu_s"],
            "campaign_wall_s": d["campaign_wall_s"], "run_s": d["run_s"],
            "rows_ok": d["rows_ok"],
            "rows": d["rows"], "cluster_start_s": d["cluster"].get("start_s"),
            "cluster_close_s": d["cluster"].get("close_s"),
            "warm_up_s": d["cluster"].get("warm_up_s"), "import_s": d["import_s"],
            "case_s": case_s, "split": split, "workers_seen": workers,
            "busy_share": sum(w["busy_s"] for w in workers.values())
            / (span * max(1, len(workers))) if span > 0 else None,
            "tail_s": ends[-1] - ends[-2] if len(ends) > 1 else 0.0,
            "result_size_kb": _mean(c["size_b"]) / 1e3,
            "transfer_s": _mean(c["transfer_s"]), "client_add_s": sum(c["add_s"]),
            "client_scenario_s": sum(c["scenario_s"]),
            "client_consolidate_s": sum(c["consolidate_s"]), "report_s": d["report_s"]}


def _fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def print_run(tag: str, s: dict) -> None:
    print(f"\n== {tag}, {s['workers']} worker(s): {s['rows_ok']}/{s['rows']} rows ok")
    if s["first_error"]:
        print(f"  first error: {s['first_error']}")
    print(f"  CPU of the child and its workers {s['cpu_s']:.2f} s")
    print(f"  child process {s['process_s']:.2f} s; run_campaign call {s['run_s']:.2f} s "
          f"(its wall_s {s['campaign_wall_s']:.2f} s); imports in the client "
          f"{s['import_s']:.2f} s")
    print(f"  cluster start {_fmt(s['cluster_start_s'], '.2f')} s (of it the workers' "
          f"warm-up imports {_fmt(s['warm_up_s'], '.2f')} s), close "
          f"{_fmt(s['cluster_close_s'], '.2f')} s")
    for pid, w in sorted(s["workers_seen"].items()):
        print(f"  worker {pid}: {w['cases']} cases, busy {w['busy_s']:.2f} s, process start "
              f"to first case {w['process_to_first_case_s']:.2f} s, cluster ready to first "
              f"case {_fmt(w['ready_to_first_case_s'], '.2f')} s, {w['threads']} threads, "
              f"{w['env']}")
    print(f"  busy share {_fmt(s['busy_share'], '.3f')}, straggler tail {s['tail_s']:.2f} s")
    print(f"  per case {s['case_s']:.3f} s:")
    for k, v in s["split"].items():
        print(f"    {k:32s} {v:8.3f} s")
    print(f"  result per case {s['result_size_kb']:.1f} kB pickled, to the client in "
          f"{s['transfer_s'] * 1e3:.1f} ms (mean)")
    print(f"  client writing: parts+result.json {s['client_add_s']:.2f} s, scenario.toml "
          f"{s['client_scenario_s']:.2f} s, consolidate {s['client_consolidate_s']:.2f} s, "
          f"report {s['report_s']:.2f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("campaign", nargs="?", help="campaign file (default: the 24-case grid)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--before", help="another checkout to run the same with (PYTHONPATH)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each (the best is kept)")
    ap.add_argument("--json", help="write every measured number to this file")
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        data = child(args.campaign, args.out, args.workers[0])
        Path(args.json).write_text(json.dumps(data))
        return 0
    with tempfile.TemporaryDirectory(prefix="campaign_speed-") as tmp_name:
        tmp = Path(tmp_name)
        if args.campaign:
            campaign = Path(args.campaign).resolve()
        else:
            campaign = tmp / "speed_24.toml"
            campaign.write_text(CAMPAIGN_24.format(
                scenario=ROOT / "scenarios" / "quick_box.toml"))
        codes = ([("before", Path(args.before).resolve())] if args.before else []) \
            + [("this", ROOT)]
        print(f"campaign {campaign if args.campaign else 'speed_24 (24-case grid)'}; "
              f"OPENBLAS_NUM_THREADS={_env(ROOT)['OPENBLAS_NUM_THREADS']}; "
              f"{os.cpu_count()} cores; load {os.getloadavg()[0]:.2f}")
        results: dict[str, dict[int, dict]] = {}
        imports = {tag: cold_import_s(code) for tag, code in codes}
        for _ in range(args.repeat):
            for tag, code in codes:
                for w in args.workers:
                    s = summarise(run_child(code, campaign, w, tmp, tag))
                    best = results.setdefault(tag, {}).get(w)
                    if best is None or s["process_s"] < best["process_s"]:
                        results[tag][w] = s
        for tag, code in codes:
            print(f"\n#### {tag}: {code}; cold import of drake_plant.evaluation.runs "
                  f"{imports[tag]:.2f} s")
            for s in results[tag].values():
                print_run(tag, s)
        print("\n#### wall time (run_campaign call, report and cluster close included / "
              "child process), s")
        for tag, _ in codes:
            ws = results[tag]
            line = ", ".join(f"{w} workers {s['run_s']:.2f} / {s['process_s']:.2f}"
                             for w, s in ws.items())
            print(f"  {tag}: {line}")
            if 1 in ws and 2 in ws:
                print(f"  {tag}: speed-up 1 -> 2 workers "
                      f"{ws[1]['run_s'] / ws[2]['run_s']:.2f} x "
                      f"(child processes {ws[1]['process_s'] / ws[2]['process_s']:.2f} x); "
                      f"CPU 1 worker {ws[1]['cpu_s']:.1f} s, 2 workers {ws[2]['cpu_s']:.1f} s: "
                      f"at most {2 * ws[1]['cpu_s'] / ws[2]['cpu_s']:.2f} x on 2 free cores")
        if args.before:
            for w in args.workers:
                b, a = results["before"][w], results["this"][w]
                print(f"  {w} workers: before / this "
                      f"{b['run_s'] / a['run_s']:.2f} x (child processes "
                      f"{b['process_s'] / a['process_s']:.2f} x; "
                      f"CPU {b['cpu_s'] / a['cpu_s']:.2f} x)")
        if args.json:
            Path(args.json).write_text(json.dumps({"imports": imports, "results": results},
                                                  indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
