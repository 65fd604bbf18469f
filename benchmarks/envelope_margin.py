"""The cycle envelope's margin: the stuck electrode against the hour soak (issue 14).

Replays two recordings of the evaluation (``scenarios/paper``) through the
envelope sensor (the adaptive sensor with ``cycle_envelope=True``) at several
``envelope_margin`` values and prints, per margin: the electrode's detection
time and the spring force reached by then (and the momentum observer's, with
the evaluation's thresholds), the false alarms of the hour soak (friction
falling 30 %, payload declared 11.4 kg for 12 kg), the same soak with its
drift made larger (``--drift``: the residue's drift since the learning cycles,
times the factor, added to the measured current), and an hour of the synthetic
work cell of ``vcs_fmu.testing.synthetic`` (another robot and program, random waits).

The recordings are made once if missing (no sensor in the loop, as ``vcs
evaluate`` records): the electrode in about a minute; the soak is an hour of
simulation (tens of minutes; ``vcs evaluate`` saves the same arrays with
``tasks.task_soak_record``). Each replay through the C core takes seconds.

Usage: ``.venv/bin/python benchmarks/envelope_margin.py [--margins 0.3 0.2 0.1]
[--drift 2 2.5 3] [--soak out/envelope/soak.npz] [--electrode out/envelope/electrode.npz]
[--sensor fmu|python]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from drake_plant.evaluation import tasks as T
from drake_plant.scenario import load_scenario
from drake_plant.testbed import sensor_params
from vcs_fmu.interface import make_sensor
from vcs_fmu.params import SensorParams
from vcs_fmu.results import score_detections

FOLDER = Path(__file__).resolve().parents[1] / "scenarios" / "paper"
OBSERVER_GAIN = 50.0                                      # evaluation.toml [observer]
OBSERVER_THRESHOLD_NM = [28.08, 48.32, 25.95, 1.33, 4.26, 1.38]   # docs/evaluation.md
CHUNK = 100_000


def record_electrode(path: Path) -> None:
    """The electrode of ``task_electrode`` (evaluation.toml [electrode]), no reaction."""
    from drake_plant.evaluation.runs import StuckElectrode, record

    sc = load_scenario(FOLDER / "electrode.toml")
    el = StuckElectrode(attach_time_s=T.segment_time(sc, 4, "up from weld"),
                        stiffness_n_m=1.0e5, damping_n_s_m=500.0, break_force_n=2000.0)
    rec = record(sc, electrode=el)
    np.savez(path, measured=rec.measured_current, model=rec.model_current,
             request=rec.adapt_request, time=rec.time, force=rec.force[:, -1],
             observer=T.observer_residual(sc, rec, OBSERVER_GAIN),
             events=json.dumps(rec.events), window=rec.window_s,
             params=json.dumps(rec.params.to_dict()))


def run_chunked(sensor, meas, model, req):
    """collision and envelope_collision (T, n) of a long replay, in chunks."""
    coll = np.zeros(meas.shape, bool)
    env = np.zeros(meas.shape, bool)
    for a in range(0, len(meas), CHUNK):
        b = min(len(meas), a + CHUNK)
        tr = sensor.run(meas[a:b], model[a:b], None if req is None else req[a:b])
        coll[a:b] = tr.collision
        env[a:b] = tr.envelope_collision
    return coll, env


def electrode_rows(path: Path, margins, kind):
    d = np.load(path)
    events = json.loads(str(d["events"]))
    tm, force, win = d["time"], d["force"], float(d["window"])
    force = force[:, -1] if force.ndim == 2 else force          # the electrode's spring
    base = SensorParams.from_dict(json.loads(str(d["params"])))

    def first(flags):
        cols, fas = score_detections(tm, flags, events, window_s=win)
        c = cols[0]
        if not c["detected"]:
            return "missed", len(fas)
        ms = round((c["detection_time"] - c["onset_time"]) * 1000)
        n = T.force_until(tm, force, c["onset_time"], c["detection_time"])
        return f"{ms} ms, {n:.0f} N", len(fas)

    out = {"observer": first(np.abs(d["observer"]) > np.asarray(OBSERVER_THRESHOLD_NM))}
    ad = make_sensor(kind, T.replay_params(base, "adaptive"))
    out["adaptive"] = first(ad.run(d["measured"], d["model"], d["request"]).collision)
    for m in margins:
        s = make_sensor(kind, T.replay_params(base, "envelope").replace(envelope_margin=m))
        out[m] = first(s.run(d["measured"], d["model"], d["request"]).collision)
    return out


def soak_drift(meas, model, req, params, kind, period_s, dt):
    """D (T, n): the residue's drift since the learning cycles, per point of the cycle (R
    averaged over 5 cycles around each cycle, minus R of the first 3 cycles)."""
    s = make_sensor(kind, params)
    R = np.zeros(meas.shape)
    for a in range(0, len(meas), CHUNK):
        b = min(len(meas), a + CHUNK)
        R[a:b] = s.run(meas[a:b], model[a:b], req[a:b]).residue
    P = int(round(period_s / dt))
    nc = len(R) // P
    C = R[:nc * P].reshape(nc, P, -1)
    cs = np.concatenate([np.zeros((1,) + C.shape[1:]), np.cumsum(C, axis=0)])
    lo = np.clip(np.arange(nc) - 2, 0, None)
    hi = np.clip(np.arange(nc) + 3, None, nc)
    D = (cs[hi] - cs[lo]) / (hi - lo)[:, None, None] - C[:3].mean(axis=0)
    D[:3] = 0.0
    full = np.zeros_like(R)
    full[:nc * P] = D.reshape(-1, R.shape[1])
    full[nc * P:] = D[-1, :len(R) - nc * P]
    return full


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--margins", type=float, nargs="+", default=[0.3, 0.2, 0.15, 0.1, 0.08, 0.07])
    ap.add_argument("--drift", type=float, nargs="*", default=[2.0, 2.5, 3.0],
                    help="soak drift factors to add (1 = the soak as recorded)")
    ap.add_argument("--soak", type=Path, default=Path("out/envelope/soak.npz"))
    ap.add_argument("--electrode", type=Path, default=Path("out/envelope/electrode.npz"))
    ap.add_argument("--sensor", choices=("fmu", "python"), default="fmu")
    ap.add_argument("--no-work-cell", action="store_true")
    args = ap.parse_args()
    for p in (args.soak, args.electrode):
        p.parent.mkdir(parents=True, exist_ok=True)
    if not args.electrode.exists():
        print(f"recording the electrode to {args.electrode} ...", flush=True)
        record_electrode(args.electrode)
    if not args.soak.exists():
        print(f"recording the hour soak to {args.soak} (an hour of simulation) ...", flush=True)
        T.task_soak_record(str(FOLDER / "soak.toml"), str(args.soak), None)

    el = electrode_rows(args.electrode, args.margins, args.sensor)
    print(f"electrode: observer {el['observer'][0]}, adaptive {el['adaptive'][0]}")

    sc = load_scenario(FOLDER / "soak.toml")
    d = np.load(args.soak)
    meas, model, req, tm = d["measured"], d["model"], d["request"], d["time"]
    period, dt = float(d["period"]), sc.run.time_step_s
    soak_base = T.replay_params(sensor_params(sc, meas.shape[1], dt, period), "envelope")
    D = soak_drift(meas, model, req, soak_base, args.sensor, period, dt) if args.drift else None
    cell = None
    if not args.no_work_cell:
        from vcs_fmu.testing.synthetic import work_cell_currents

        cell = work_cell_currents(duration_s=3600.0, seed=7)
        cell_base = SensorParams(n_joints=6, learning_cycles=3, cycle_envelope=True,
                                 cycle_period_s=cell.cycle_period_s)
        cell_req = np.zeros(len(cell.time), bool)
        cell_req[5:] = True

    head = ["margin", "electrode DT, force", "electrode false alarms", "soak false alarms"]
    head += [f"soak, drift x{f:g}" for f in args.drift]
    head += [] if cell is None else ["work cell hour (seed 7)"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for m in args.margins:
        row = [f"{m:g}", el[m][0], str(el[m][1])]
        p = soak_base.replace(envelope_margin=m)
        for f in [1.0, *args.drift]:
            mm = meas if f == 1.0 else meas + (f - 1.0) * D
            coll, _ = run_chunked(make_sensor(args.sensor, p), mm, model, req)
            _, fas = score_detections(tm, coll, [], window_s=0.5)
            row.append(str(len(fas)))
        if cell is not None:
            s = make_sensor(args.sensor, cell_base.replace(envelope_margin=m))
            coll, _ = run_chunked(s, cell.measured_current, cell.model_current, cell_req)
            _, fas = score_detections(cell.time, coll, [], window_s=0.5)
            row.append(str(len(fas)))
        print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
