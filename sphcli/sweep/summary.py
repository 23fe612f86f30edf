"""sweep.csv and sweep.json: one row per member, rewritten (atomically) at every change of a
member's state, so that an interrupted or killed sweep leaves a complete, current table."""
from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import os
from pathlib import Path

from sphcli.sweep.members import Member, plain
from sphcli.sweep.metrics import METRIC_COLUMNS
from sphcli.sweep.study import Study

CSV = "sweep.csv"
JSON = "sweep.json"
OK = ("completed", "stopped")
# status, then the sweep's own numbers, then what the run directory says
HEAD = ("name", "repeat")
TAIL = ("status", "exit_code", "wall_time_s", "reused") + METRIC_COLUMNS
LAST = ("run_dir", "error")


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return str(value)


def write_atomic(path: Path, text: str) -> None:
    """Write via a temporary file and a rename: a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class Summary:
    def __init__(self, study: Study, members: list[Member], out: Path, info: dict):
        self.study = study
        self.out = Path(out)
        self.info = info  # executor, workers, ... recorded in sweep.json
        self.started = _now()
        self.params = list(study.parameter_keys)
        self.extra = [m.name for m in study.metrics]
        self.columns = [*HEAD, *self.params, *TAIL, *self.extra, *LAST]
        self.rows = {m.name: {**dict.fromkeys(self.columns), "name": m.name,
                              "repeat": m.repeat, **m.param_dict, "status": "pending",
                              "run_dir": str((self.out / m.name).resolve())}
                     for m in members}
        self.params_of = {m.name: m.param_dict for m in members}

    def set(self, name: str, **values) -> None:
        """Change a member's row (non-finite numbers as empty); call write() to save."""
        self.rows[name].update({k: (None if isinstance(v, float) and not math.isfinite(v)
                                    else v)
                                for k, v in values.items() if k in self.columns})

    def update(self, name: str, **values) -> None:
        self.set(name, **values)
        self.write()

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(("completed", "stopped", "failed", "interrupted", "running",
                             "pending"), 0)
        for row in self.rows.values():
            out[row["status"]] = out.get(row["status"], 0) + 1
        return out

    def all_ok(self) -> bool:
        return all(row["status"] in OK for row in self.rows.values())

    def write(self, finished: bool = False) -> None:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        for row in self.rows.values():
            w.writerow([_cell(row[c]) for c in self.columns])
        write_atomic(self.out / CSV, buf.getvalue())
        doc = {
            "study": str(self.study.path), "name": self.study.name,
            "description": self.study.description, "case": str(self.study.case),
            "threads": self.study.threads, "repeats": self.study.repeats,
            "set": {k: plain(v) for k, v in self.study.fixed},
            "parameters": self.params, "metrics": self.extra, **self.info,
            "started": self.started, "updated": _now(), "finished": finished,
            "counts": self.counts(),
            "members": [{**{k: v for k, v in row.items() if k not in self.params},
                         "parameters": self.params_of[name]}
                        for name, row in self.rows.items()],
        }
        write_atomic(self.out / JSON, json.dumps(doc, indent=2, default=str,
                                           allow_nan=False) + "\n")
