"""vcs campaign: campaign files, the case design, the Dask engine, the stored rows, the bounds."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from drake_plant.evaluation import campaign as C
from drake_plant.evaluation import campaign_report as R
from drake_plant.scenario import scenario_from_raw

ROOT = Path(__file__).resolve().parent.parent
TINY = ROOT / "scenarios" / "campaigns" / "tiny.toml"


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(f'[campaign]\nscenario = "{ROOT / "scenarios" / "quick_box.toml"}"\n' + text)
    return p


def _rows_without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


# -- statistics ------------------------------------------------------------------------
@pytest.mark.parametrize("k,n", [(0, 1), (0, 10), (3, 10), (9, 10), (10, 10), (199, 200),
                                 (200, 200), (57, 91)])
def test_clopper_pearson_equals_scipy_binomtest_exact(k, n):
    from scipy.stats import binomtest

    two = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert R.clopper_pearson(k, n, 0.95, sided="two") == pytest.approx((two.low, two.high),
                                                                       abs=1e-12)
    # the one-sided 95 % lower bound is the lower end of the two-sided 90 % interval
    ninety = binomtest(k, n).proportion_ci(confidence_level=0.90, method="exact")
    assert R.clopper_pearson(k, n)[0] == pytest.approx(ninety.low, abs=1e-12)


def test_clopper_pearson_of_200_out_of_200_is_the_rule_of_three():
    low = R.clopper_pearson(200, 200)[0]
    assert low == pytest.approx(0.05 ** (1 / 200), rel=1e-12)     # (1 - p)^n ... p^n = 0.05
    assert 1 - low == pytest.approx(3 / 200, rel=0.01)


@pytest.mark.parametrize("k", [0, 1, 4, 30])
def test_poisson_upper_bound_leaves_5_percent_below(k):
    from scipy.stats import poisson

    mu = R.poisson_upper(k)
    assert poisson.cdf(k, mu) == pytest.approx(0.05, abs=1e-9)
    if k == 0:
        assert mu == pytest.approx(-np.log(0.05))


def test_detection_stats_count_only_ok_cases_with_a_collision():
    rows = [dict(status="ok", n_collisions=1, detected=True, false_alarms=0, simulated_s=3600),
            dict(status="ok", n_collisions=2, detected=False, false_alarms=2, simulated_s=3600),
            dict(status="ok", n_collisions=0, detected=None, false_alarms=1, simulated_s=3600),
            dict(status="error", n_collisions=None, detected=None, false_alarms=None,
                 simulated_s=None)]
    d = R.detection_stats(rows)
    assert (d["k"], d["n"], d["p"]) == (1, 2, 0.5)
    fa = R.false_alarm_stats(rows)
    assert (fa["k"], fa["hours"]) == (3, 3.0)
    assert fa["high"] == pytest.approx(R.poisson_upper(3) / 3.0)


# -- campaign files --------------------------------------------------------------------
BAD = [
    ('sensors = ["basic", "psychic"]\n', "[campaign] sensors", "psychic"),
    ('method = "latin"\n', "[campaign] method", "latin"),
    ('method = "sobol"\n', "[campaign] samples", "positive integer"),
    ('colour = "red"\n', "[campaign] colour", "unknown key"),
    ('[[factors]]\nkey = "drives.sede"\nvalues = [1]\n', "[[factors]] #1 key", "sede"),
    ('[[factors]]\nkey = "obstacles.crate.mass_kg"\nvalues = [1.0]\n', "[[factors]] #1 key",
     "cardboard_box"),
    ('[[factors]]\nkey = "obstacles.cardboard_box.position_m[3]"\nvalues = [1.0]\n',
     "[[factors]] #1 key", "element 3"),
    ('[[factors]]\nkey = "obstacles.cardboard_box.mass_kg"\nvalues = [-5.0]\n',
     "[[factors]] 'obstacles.cardboard_box.mass_kg' value -5.0", "mass_kg"),
    ('[[factors]]\nkey = "drives.seed"\nrange = [1, 9]\n', "[[factors]] 'drives.seed' range",
     "grid takes values"),
    ('[[factors]]\nkey = "drives.seed"\nvalues = [1]\nstep = 2\n', "[[factors]] #1 step",
     "unknown key"),
    ('[[factors]]\nkey = "run.cycles"\nvalues = ["two"]\n', "[[factors]] 'run.cycles'",
     "number"),
    ('[observer]\nmargin = -1\n', "[observer] margin", "positive"),
    ('[plot]\nx = 1\n', "[plot]", "unknown section"),
]


@pytest.mark.parametrize("text,where,what", BAD)
def test_bad_campaign_file_gets_a_one_line_error_naming_file_section_and_key(
        tmp_path, text, where, what):
    path = _write(tmp_path, text)
    with pytest.raises(C.CampaignError) as err:
        C.load_campaign(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert where in msg and what in msg, msg


def test_cli_prints_a_bad_campaign_file_as_one_line_with_status_2(tmp_path, capsys):
    from vcs_cli import main

    path = _write(tmp_path, 'method = "latin"\n')
    assert main(["campaign", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(path) in err and "method" in err


def test_factor_keys_reach_tables_named_entries_and_vector_elements(tmp_path):
    path = _write(tmp_path, """
[[factors]]
key = "obstacles.cardboard_box.position_m[1]"
values = [0.25]
[[factors]]
key = "program.moves.left to right.speed_m_s"
values = [0.3]
[[factors]]
key = "obstacles.cardboard_box.support.material"
values = ["steel"]
[[factors]]
key = "sensor.alpha"
values = [1.2]
[[factors]]
key = "model_error.mass_frac[2]"
values = [0.2]
""")
    camp = C.load_campaign(path)
    base = scenario_from_raw(camp.base)
    sc = camp.case_scenario(0)
    ob, ob0 = sc.obstacles[0], base.obstacles[0]
    assert ob.position_m == [ob0.position_m[0], 0.25, ob0.position_m[2]]
    assert ob.support.material == "steel" and ob.support.size_m == ob0.support.size_m
    move = next(m for m in sc.moves if m.name == "left to right")
    assert move.speed_m_s == 0.3
    assert [m.speed_m_s for m in sc.moves if m.name != "left to right"] == \
        [m.speed_m_s for m in base.moves if m.name != "left to right"]
    assert sc.sensor["alpha"] == 1.2 and sc.sensor["learning_cycles"] == 1
    frac0 = base.model_error.mass_frac
    assert sc.model_error.mass_frac == frac0[:2] + [0.2] + frac0[3:]
    assert camp.base.data["obstacles"][0]["position_m"] == ob0.position_m   # base unchanged


# -- the design of cases -----------------------------------------------------------------
def test_grid_runs_every_combination_in_order():
    camp = C.load_campaign(TINY)
    assert camp.cases == ((10.0, 1), (10.0, 2), (15.0, 1), (15.0, 2))


@pytest.mark.parametrize("method", ["random", "sobol"])
def test_sampled_cases_are_a_function_of_the_seed_within_their_ranges(tmp_path, method):
    text = f"""method = "{method}"
samples = 16
seed = SEED
[[factors]]
key = "obstacles.cardboard_box.mass_kg"
range = [5.0, 20.0]
[[factors]]
key = "drives.seed"
range = [1, 1000]
[[factors]]
key = "obstacles.cardboard_box.material"
values = ["paper_cardboard", "polystyrene"]
"""
    a = C.load_campaign(_write(tmp_path, text.replace("SEED", "3"), "a.toml"))
    b = C.load_campaign(_write(tmp_path, text.replace("SEED", "3"), "b.toml"))
    c = C.load_campaign(_write(tmp_path, text.replace("SEED", "4"), "c.toml"))
    assert a.cases == b.cases and a.cases != c.cases and a.n_cases == 16
    mass = [x[0] for x in a.cases]
    seeds = [x[1] for x in a.cases]
    assert all(5.0 <= m <= 20.0 for m in mass) and len(set(mass)) == 16
    assert all(isinstance(s, int) and 1 <= s <= 1000 for s in seeds)
    assert {x[2] for x in a.cases} == {"paper_cardboard", "polystyrene"}


# -- the store ----------------------------------------------------------------------------
def _fake_case(camp, k, delay):
    return {"case": k, "result": {"case": k},
            "rows": [C._row(camp, k, s, status="ok", n_collisions=1, detected=True,
                            detection_delay=delay, false_alarms=0, simulated_s=6.0, wall_s=1.0)
                     for s in camp.sensors]}


def test_a_case_written_twice_is_counted_once(tmp_path):
    camp = C.load_campaign(TINY)
    store = C.ResultStore(tmp_path, camp)
    store.add(_fake_case(camp, 0, 0.01))
    store.add(_fake_case(camp, 1, 0.01))
    store.consolidate()
    store.add(_fake_case(camp, 1, 0.02))           # a retried case arrives again
    store.add(_fake_case(camp, 1, 0.03))
    rows = store.read_rows()
    assert [(r["case"], r["sensor"]) for r in rows] == [(0, "basic"), (0, "adaptive"),
                                                        (1, "basic"), (1, "adaptive")]
    assert store.consolidate() == 4
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "cases.parquet").to_pylist()
    assert len(table) == 4 and [r["detection_delay"] for r in table][2:] == [0.03, 0.03]
    assert list(pq.read_schema(tmp_path / "cases.parquet").names) == \
        list(C.ROW_COLUMNS) + ["obstacles.cardboard_box.mass_kg", "drives.seed"]
    assert store.done_cases() == {0, 1}


def test_an_output_folder_of_another_campaign_is_refused(tmp_path):
    camp = C.load_campaign(TINY)
    store = C.ResultStore(tmp_path, camp)
    store.add(_fake_case(camp, 0, 0.01))
    with pytest.raises(ValueError, match="--resume"):
        C.ResultStore(tmp_path, camp)
    other = _write(tmp_path, '[[factors]]\nkey = "drives.seed"\nvalues = [7]\n')
    with pytest.raises(ValueError, match="another campaign"):
        C.ResultStore(tmp_path, C.load_campaign(other), resume=True)


# -- running cases -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = C.run_campaign(TINY, out, serial=True, quiet=True)
    return out, res


def test_a_serial_campaign_writes_rows_results_and_a_report(serial_run):
    out, res = serial_run
    rows = res["rows"]
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    assert all(r["n_collisions"] == 1 and r["detected"] for r in rows)
    # the basic sensor is the paper's: alpha = 1, no adaptation request
    result = json.loads((out / "cases" / "2" / "result.json").read_text())
    assert result["sensors"]["basic"]["sensor_params"]["alpha"] == 1.0
    assert result["sensors"]["basic"]["adaptation"]["requested"] is False
    assert result["sensors"]["adaptive"]["sensor_params"]["alpha"] == 1.1
    assert result["factors"] == {"obstacles.cardboard_box.mass_kg": 15.0, "drives.seed": 1}
    assert "--case 2" in result["rerun"]
    report = (out / "report.md").read_text()
    assert "Clopper-Pearson" in report and (out / "detection.png").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sensors"]["basic"]["detection"]["low"] == pytest.approx(
        R.clopper_pearson(4, 4)[0])
    from drake_plant.scenario import load_scenario

    sc = load_scenario(out / "cases" / "2" / "scenario.toml")
    assert sc.obstacles[0].mass_kg == 15.0 and sc.drives.seed == 1


def test_the_envelope_detector_gives_rows_and_results_on_the_tiny_campaign(tmp_path):
    text = TINY.read_text().replace('sensors = ["basic", "adaptive"]',
                                    'sensors = ["adaptive", "envelope"]')
    text = text.replace("values = [1, 2]", "values = [1]").replace(
        'scenario = "../quick_box.toml"', f'scenario = "{ROOT / "scenarios" / "quick_box.toml"}"')
    path = tmp_path / "tiny_envelope.toml"
    path.write_text(text)
    res = C.run_campaign(path, tmp_path / "out", serial=True, quiet=True)
    rows = res["rows"]
    assert sorted((r["case"], r["sensor"]) for r in rows) == [
        (0, "adaptive"), (0, "envelope"), (1, "adaptive"), (1, "envelope")]
    assert all(r["status"] == "ok" for r in rows)
    result = json.loads((tmp_path / "out" / "cases" / "1" / "result.json").read_text())
    env = result["sensors"]["envelope"]
    assert env["sensor_params"]["cycle_envelope"] and env["adaptation"]["requested"]
    assert result["sensors"]["adaptive"]["sensor_params"]["cycle_envelope"]   # the default
    assert isinstance(env["envelope_standby"]["stood_down"], bool)
    assert "envelope" in C.DETECTORS and "envelope" in C.load_campaign(
        ROOT / "scenarios" / "campaigns" / "box_spread.toml").sensors


def test_case_k_reruns_one_case_alone_with_the_same_rows(serial_run, tmp_path, capsys):
    import shutil

    from vcs_cli import main

    out = tmp_path / "copy"
    shutil.copytree(serial_run[0], out)
    (out / "cases.parquet").unlink()
    assert main(["campaign", str(TINY), "--case", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "case 1 basic: 1 collisions, detected True" in printed
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "cases.parquet").to_pylist()
    assert _rows_without_wall(rows) == _rows_without_wall(
        [r for r in serial_run[1]["rows"] if r["case"] == 1])


def test_two_worker_cluster_gives_the_serial_rows(serial_run, tmp_path):
    res = C.run_campaign(TINY, tmp_path, workers=2, quiet=True, report=False)
    assert _rows_without_wall(res["rows"]) == _rows_without_wall(serial_run[1]["rows"])


def test_a_local_cluster_listens_on_this_machine_only():
    from drake_plant.evaluation.engine import Engine

    with Engine(workers=2) as engine:
        assert engine.cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        # the sockets the dashboard's server really listens on (its link names the
        # scheduler's host whatever it binds)
        bound = [sock.getsockname()[0]
                 for sock in engine.cluster.scheduler.http_server._sockets.values()]
        assert bound and set(bound) == {"127.0.0.1"}


def _imported(name):
    import sys

    return name in sys.modules


def test_every_worker_imports_the_testbed_before_the_first_task_and_closes_in_the_background():
    from drake_plant.evaluation.engine import Engine

    engine = Engine(workers=2, warm_up=C.WORKER_MODULES)
    with engine:
        assert len(engine.warm_up_s) == 2
        assert all(engine.client.run(_imported, "pydrake.systems.analysis").values())
        cluster = engine.cluster
        engine.close(wait=False)
    engine.wait_closed()
    assert engine.client is None and engine.cluster is None and cluster.status.name == "closed"


@pytest.mark.skipif("forkserver" not in __import__("multiprocessing").get_all_start_methods(),
                    reason="no fork server on this platform")
def test_local_workers_are_forked_from_a_server_that_imported_the_testbed():
    """The workers' parent is the fork server (not this process, which spawns otherwise),
    and the server imported the warm-up modules: forked workers start with them."""
    import multiprocessing
    import os

    from drake_plant.evaluation.engine import Engine

    with Engine(workers=2, warm_up=C.WORKER_MODULES) as engine:
        parents = set(engine.client.run(os.getppid).values())
    assert os.getpid() not in parents and len(parents) == 1
    assert set(multiprocessing.forkserver._forkserver._preload_modules) >= set(C.WORKER_MODULES)


def test_workers_that_cannot_import_the_project_stop_the_campaign_at_the_start():
    from drake_plant.evaluation.engine import Engine

    with pytest.raises(RuntimeError, match="workers cannot import no_such_module_of_ours"):
        with Engine(workers=2, warm_up=("no_such_module_of_ours",)):
            pass


def test_a_campaign_runs_on_a_tls_cluster_and_gives_the_serial_rows(serial_run, tmp_path):
    seen = []
    res = C.run_campaign(TINY, tmp_path, workers=2, quiet=True, report=False, security=True,
                         on_case=lambda case, engine: seen.append(
                             engine.cluster.scheduler_address))
    assert seen and all(a.startswith("tls://127.0.0.1:") for a in seen)
    assert _rows_without_wall(res["rows"]) == _rows_without_wall(serial_run[1]["rows"])


_CLIENT = """
import sys
from dask.distributed import Client
from distributed.security import Security
security = Security.temporary() if sys.argv[2] == "other" else None
try:
    client = Client(sys.argv[1], security=security, timeout="5s")
    print("connected", client.submit(sum, [1, 2]).result(timeout=10))
except Exception as exc:
    print("refused", type(exc).__name__)
"""


def test_a_client_without_the_cluster_s_certificate_is_refused():
    """A TLS cluster's own client works; a client with no certificate, or with one of
    another authority, or over plain TCP, connects to nothing (each in a fresh process)."""
    import subprocess
    import sys

    from drake_plant.evaluation.engine import Engine

    with Engine(workers=2, security=True) as engine:
        address = engine.cluster.scheduler_address
        assert engine.client.submit(sum, [1, 2]).result(timeout=30) == 3
        for addr, cert in ((address, "none"), (address, "other"),
                           (address.replace("tls://", "tcp://"), "none")):
            run = subprocess.run([sys.executable, "-c", _CLIENT, addr, cert],
                                 capture_output=True, text=True, timeout=120)
            assert "connected" not in run.stdout, (addr, cert, run.stdout)
            assert "refused" in run.stdout or run.returncode != 0, (addr, cert,
                                                                    run.stderr[-500:])


def test_an_unreachable_scheduler_is_a_clear_error_at_once():
    import socket
    import time

    from drake_plant.evaluation.engine import Engine

    with socket.socket() as sock:                 # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(ValueError, match=f"cannot reach tcp://127.0.0.1:{port}: .*refused"):
        with Engine(scheduler=f"tcp://127.0.0.1:{port}"):
            pass
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(ValueError, match="not a scheduler address"):
        with Engine(scheduler="127.0.0.1"):
            pass


def test_a_full_disk_mid_campaign_keeps_what_finished_and_resume_completes(
        serial_run, tmp_path, monkeypatch):
    import errno

    from drake_plant.evaluation.campaign_store import ResultStore
    from vcs_fmu.outputs import OutputError

    real_add = ResultStore.add
    written = []

    def add_until_full(self, case):
        if len(written) == 2:
            raise OSError(errno.ENOSPC, "No space left on device",
                          str(self.parts / f"{case['case']}.parquet"))
        written.append(case["case"])
        real_add(self, case)

    monkeypatch.setattr(ResultStore, "add", add_until_full)
    with pytest.raises(OutputError, match=r"cannot write the results of case \d.*No space "
                                          r"left on device.*2 cases finished before are kept"
                                          r".*--resume"):
        C.run_campaign(TINY, tmp_path, serial=True, quiet=True)
    monkeypatch.setattr(ResultStore, "add", real_add)
    res = C.run_campaign(TINY, tmp_path, serial=True, quiet=True, resume=True, report=False)
    assert res["skipped"] == 2 and res["ran"] == 2
    assert _rows_without_wall(res["rows"]) == _rows_without_wall(serial_run[1]["rows"])


def test_a_case_over_its_time_limit_is_an_error_row(tmp_path):
    path = _write(tmp_path, 'name = "slow"\nsensors = ["basic"]\ncase_timeout_s = 0.2\n'
                            '[[factors]]\nkey = "drives.seed"\nvalues = [1]\n')
    res = C.run_campaign(path, tmp_path / "out", serial=True, quiet=True, report=False)
    (row,) = res["rows"]
    assert row["status"] == "error" and "case_timeout_s = 0.2 s" in row["error"]
    with pytest.raises(C.CampaignError, match="case_timeout_s: must be a positive number"):
        C.load_campaign(_write(tmp_path, "case_timeout_s = -1\n[[factors]]\n"
                                         'key = "drives.seed"\nvalues = [1]\n', "bad.toml"))


def test_tls_options_are_checked_before_anything_runs(tmp_path):
    from drake_plant.evaluation.engine import tls_security

    assert tls_security() is None and tls_security(tls=True) is True
    with pytest.raises(ValueError, match="--tls-ca-file: .* not found"):
        tls_security(ca_file=str(tmp_path / "ca.pem"), cert=str(tmp_path / "c.pem"))
    (tmp_path / "ca.pem").write_text("x")
    with pytest.raises(ValueError, match="needs --tls-ca-file and --tls-cert"):
        tls_security(ca_file=str(tmp_path / "ca.pem"))
    with pytest.raises(ValueError, match="temporary certificates"):
        tls_security(tls=True, ca_file=str(tmp_path / "ca.pem"))


@pytest.mark.slow
def test_a_worker_killed_mid_campaign_loses_nothing_and_counts_nothing_twice(serial_run,
                                                                             tmp_path):
    killed = []

    def kill_a_busy_worker(case, engine):
        if killed:
            return
        busy = [w for w, keys in engine.client.processing().items() if keys]
        pid = engine.worker_pids()[busy[0]]
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    res = C.run_campaign(TINY, tmp_path, workers=2, quiet=True, report=False,
                         on_case=kill_a_busy_worker)
    assert killed
    keys = [(r["case"], r["sensor"]) for r in res["rows"]]
    assert len(keys) == len(set(keys)) == 8
    assert _rows_without_wall(res["rows"]) == _rows_without_wall(serial_run[1]["rows"])
    assert sorted(int(p.name) for p in (tmp_path / "cases").iterdir()) == [0, 1, 2, 3]


def test_resume_after_an_interrupt_runs_only_the_missing_cases(serial_run, tmp_path):
    seen = []

    def stop_after_two(case, engine):
        seen.append(case["case"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        C.run_campaign(TINY, tmp_path, serial=True, quiet=True, on_case=stop_after_two)
    import pyarrow.parquet as pq

    kept = pq.read_table(tmp_path / "cases.parquet").to_pylist()
    assert sorted({r["case"] for r in kept}) == sorted(seen)
    with pytest.raises(ValueError, match="--resume"):
        C.run_campaign(TINY, tmp_path, serial=True, quiet=True)
    again = []
    res = C.run_campaign(TINY, tmp_path, serial=True, quiet=True, resume=True,
                         on_case=lambda case, engine: again.append(case["case"]))
    assert sorted(again) == sorted(set(range(4)) - set(seen))
    assert (res["ran"], res["skipped"]) == (2, 2)
    assert _rows_without_wall(res["rows"]) == _rows_without_wall(serial_run[1]["rows"])


def test_a_case_that_raises_is_an_error_row(tmp_path):
    path = _write(tmp_path, """sensors = ["basic", "adaptive", "observer"]
[[factors]]
key = "sensor.coll_bias0"
values = [-1.0]
""")
    res = C.run_campaign(path, tmp_path / "out", serial=True, quiet=True)
    rows = res["rows"]
    assert [r["sensor"] for r in rows] == ["basic", "adaptive", "observer"]
    assert all(r["status"] == "error" and "coll_bias0" in r["error"] for r in rows)
    assert res["failed"] == 1
    result = json.loads((tmp_path / "out" / "cases" / "0" / "result.json").read_text())
    assert result["status"] == "error" and "coll_bias0" in result["error"]
    assert "error" in (tmp_path / "out" / "report.md").read_text()
