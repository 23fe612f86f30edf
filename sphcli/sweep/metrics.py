"""What the summary reports of a member, read back from its run directory alone."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from sphcli.sweep.study import Metric

# run.json key -> summary column
RUN_JSON = {"status": "run_status", "particles": "particles", "steps": "steps",
            "t_end": "final_time", "wall_time_s": "run_wall_time_s",
            "setup_time_s": "setup_time_s", "particle_steps_per_s": "particle_steps_per_s"}
# The standard metrics taken from diagnostics.csv (Metric.name is column_reduction).
DIAGNOSTICS = {"max_density_error": Metric("max_density_error", "max"),
               "max_penetrations": Metric("penetrations", "max"),
               "kinetic_energy_end": Metric("kinetic_energy", "end")}
METRIC_COLUMNS = tuple(RUN_JSON.values()) + tuple(DIAGNOSTICS)

_REDUCE = {"end": lambda a: a[-1], "max": np.nanmax, "min": np.nanmin, "mean": np.nanmean}


def read_run_json(run_dir: Path) -> dict | None:
    """run.json, or None when it is missing or unreadable (a run killed before writing it,
    or a file cut short)."""
    try:
        return json.loads((Path(run_dir) / "run.json").read_text())
    except (OSError, ValueError):
        return None


def collect(run_dir: Path, extra: tuple[Metric, ...] = ()) -> dict:
    """The summary's metric columns of one run directory (None where it has no value):
    RUN_JSON's keys, then max |rho/rho0 - 1| and the most penetrations over the frames, the
    kinetic energy of the last frame, then each extra metric (column_end, column_max, ...)."""
    from sphcli.io import read_diagnostics

    run_dir = Path(run_dir)
    out = dict.fromkeys(METRIC_COLUMNS + tuple(m.name for m in extra))
    info = read_run_json(run_dir) or {}
    for key, column in RUN_JSON.items():
        out[column] = info.get(key)
    try:
        diag = read_diagnostics(run_dir / "diagnostics.csv")
    except (OSError, ValueError):
        return out
    for name, metric in (*DIAGNOSTICS.items(), *((m.name, m) for m in extra)):
        values = diag.get(metric.column)
        if values is not None and len(values) and values.dtype.kind in "fi":
            value = _REDUCE[metric.reduce](values)
            out[name] = value.item() if isinstance(value, np.generic) else value
            if isinstance(out[name], float) and not math.isfinite(out[name]):
                out[name] = None
    return out
