"""The results of a campaign on disk: ``cases.parquet``, its part files and ``cases/<case>/``."""

from __future__ import annotations

import copy
import functools
import json
import os
from pathlib import Path
from typing import Any

from drake_plant.evaluation.campaign_file import Campaign, is_finite_number
from drake_plant.evaluation.campaign_report import rerun_command
from drake_plant.scenario import resolve_arm_file
from vcs_fmu.results import json_default

__all__ = ["ROW_COLUMNS", "ResultStore", "write_text"]

#: ``result.json`` of a case: numpy values as numbers, anything else as its text.
_JSON_DEFAULT = functools.partial(json_default, unknown=str)

#: The columns of ``cases.parquet`` before the factor columns (DESIGN.md, "Campaigns").
#: ``blind``: the largest fraction of a joint's samples that neither test tested
#: (``coverage`` of the case's result.json); ``envelope_armed_s``: the envelope's armed time.
ROW_COLUMNS = ("case", "sensor", "status", "error", "n_collisions", "detected",
               "detection_delay", "force_at_detection", "false_alarms", "simulated_s", "wall_s",
               "valid", "validity", "blind", "envelope_armed_s")


# -- the results on disk -------------------------------------------------------------------
def _arrow_schema(campaign: Campaign):
    import pyarrow as pa

    fields = [("case", pa.int64()), ("sensor", pa.string()), ("status", pa.string()),
              ("error", pa.string()), ("n_collisions", pa.int64()), ("detected", pa.bool_()),
              ("detection_delay", pa.float64()), ("force_at_detection", pa.float64()),
              ("false_alarms", pa.int64()), ("simulated_s", pa.float64()),
              ("wall_s", pa.float64()), ("valid", pa.bool_()), ("validity", pa.string()),
              ("blind", pa.float64()), ("envelope_armed_s", pa.float64())]
    for i, f in enumerate(campaign.factors):
        vals = [c[i] for c in campaign.cases]
        if all(isinstance(v, bool) for v in vals):
            t = pa.bool_()
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            t = pa.int64()
        elif all(is_finite_number(v) for v in vals):
            t = pa.float64()
        else:
            t = pa.string()
        fields.append((f.key, t))
    return pa.schema(fields)


class ResultStore:
    """``DIR/cases.parquet``, its part files and ``DIR/cases/<case>/``: what has finished.

    Each finished case is written at once as ``DIR/parts/<case>.parquet`` (a
    new file, renamed into place) and its ``result.json``; :meth:`consolidate`
    folds the parts into ``cases.parquet`` (rewritten, renamed into place),
    keeping one row per (case, sensor): the last written. An interrupt loses
    at most the case being written.
    """

    def __init__(self, out: Path, campaign: Campaign, resume: bool = False,
                 single: bool = False):
        self.out = Path(out)
        self.campaign = campaign
        self.schema = _arrow_schema(campaign)
        self.parts = self.out / "parts"
        meta_file = self.out / "campaign.json"
        meta = {"name": campaign.name, "file": str(campaign.path),
                "scenario": str(campaign.scenario_path), "fingerprint": campaign.fingerprint(),
                "n_cases": campaign.n_cases, "sensors": list(campaign.sensors),
                "method": campaign.method, "seed": campaign.seed,
                "factors": [{"key": f.key, "values": f.values, "range": f.range}
                            for f in campaign.factors]}
        old = json.loads(meta_file.read_text()) if meta_file.is_file() else None
        has_rows = (self.out / "cases.parquet").is_file() or any(self.parts.glob("*.parquet"))
        if old is not None and old.get("fingerprint") != meta["fingerprint"] and has_rows:
            raise ValueError(f"{self.out}: holds the results of another campaign "
                             f"({old.get('file')}, fingerprint {old.get('fingerprint')}); "
                             f"use another --out")
        if has_rows and not resume and not single:
            raise ValueError(f"{self.out}: already holds results of this campaign; "
                             f"--resume runs the missing cases, or use another --out")
        self.parts.mkdir(parents=True, exist_ok=True)
        (self.out / "cases").mkdir(exist_ok=True)
        write_text(meta_file, json.dumps(meta, indent=1, default=list) + "\n")

    def read_rows(self) -> list[dict[str, Any]]:
        """Every row on disk (cases.parquet and the parts), one per (case, sensor)."""
        import pyarrow.parquet as pq

        rows: dict[tuple[int, str], dict] = {}
        files = []
        if (self.out / "cases.parquet").is_file():
            files.append(self.out / "cases.parquet")
        files += sorted(self.parts.glob("*.parquet"), key=lambda p: p.stat().st_mtime_ns)
        for f in files:
            try:
                table = pq.read_table(f)
            except Exception:                # a part cut short by a hard kill: run again
                continue
            for r in table.to_pylist():
                rows[(r["case"], r["sensor"])] = r
        order = {s: i for i, s in enumerate(self.campaign.sensors)}
        return [rows[k] for k in sorted(rows, key=lambda k: (k[0], order.get(k[1], 99), k[1]))]

    def done_cases(self) -> set[int]:
        """Cases with a row for every detector of the campaign."""
        have: dict[int, set] = {}
        for r in self.read_rows():
            have.setdefault(r["case"], set()).add(r["sensor"])
        need = set(self.campaign.sensors)
        return {k for k, s in have.items() if need <= s}

    def add(self, case: dict[str, Any]) -> None:
        """Write one finished case: its part file and its result.json."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        k = case["case"]
        table = pa.Table.from_pylist(case["rows"], schema=self.schema)
        tmp = self.parts / f".{k}.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.parts / f"{k}.parquet")
        folder = self.out / "cases" / str(k)
        folder.mkdir(parents=True, exist_ok=True)
        result = dict(case["result"])
        result["rerun"] = rerun_command(self.campaign, k, self.out)
        write_text(folder / "result.json",
                   json.dumps(result, indent=1, default=_JSON_DEFAULT) + "\n")

    def write_scenario(self, k: int) -> Path:
        """``cases/<k>/scenario.toml``: case k as a scenario file ``vcs simulate`` runs."""
        import tomli_w

        raw = self.campaign.case_raw(k)
        data = copy.deepcopy(raw.data)
        arm = data.setdefault("arm", {})
        arm["file"] = str(resolve_arm_file(arm.get("file", "ns12_like.urdf"), raw.path))
        data.setdefault("scenario", {})["name"] = f"{self.campaign.name}-case{k}"
        folder = self.out / "cases" / str(k)
        folder.mkdir(parents=True, exist_ok=True)
        head = (f"# Case {k} of campaign {self.campaign.name} ({self.campaign.path}),\n"
                f"# {self.campaign.scenario_path} with "
                f"{json.dumps(self.campaign.case_values(k), default=str)}\n")
        path = folder / "scenario.toml"
        write_text(path, head + tomli_w.dumps(data))
        return path

    def consolidate(self) -> int:
        """Fold the part files into ``cases.parquet``; returns its number of rows."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = list(self.parts.glob("*.parquet"))
        if not parts and (self.out / "cases.parquet").is_file():
            return pq.read_metadata(self.out / "cases.parquet").num_rows
        rows = self.read_rows()
        table = pa.Table.from_pylist(rows, schema=self.schema)
        tmp = self.out / ".cases.parquet.tmp"
        pq.write_table(table, tmp)
        os.replace(tmp, self.out / "cases.parquet")
        for p in parts:
            p.unlink(missing_ok=True)
        return len(rows)


def write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
