"""Convergence study of the standing wave's period (sphcli.validation.standing_wave) over
the particle spacing dx (3 per tank), h_over_dx (2, 2.5, 3), the kernel (wendland_c2,
cubic_spline) and the density form (summation `mass`, `continuity`), for the deep and the
shallow tank: the period error against linear theory, the damping ratio and the wall time of
each run (`sphcli run --threads 1`, one run at a time).

    python -m sphcli.validation.standing_wave_study --out runs/standing_wave_study
    python -m sphcli.validation.standing_wave_study --out runs/standing_wave_study --table
    python -m sphcli.validation.standing_wave_study --out runs/study_x --set KEY=VALUE ...

Rows are appended to OUT/study.csv as runs finish; a rerun skips the rows already there (so
an interrupted study goes on where it stopped; a failed run is tried again, and `--table`
shows a run's last row). The runs come in order of what they tell most: first every
kernel x h_over_dx x density at each tank's shipped dx, then the other two spacings,
summation density first. `--table` prints the markdown table of study.csv
(docs/convergence.md).
"""
from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

from sphcli.data import cases_dir
from sphcli.validation.standing_wave import (
    TANKS,
    gauge_signals,
    linear_period,
    measure,
    settled_depth,
)

# Each divides the tank's length and depth (no block rounding): deep 0.5 x 0.35 m at 21, 28
# and 35 particles per depth, shallow 1.08 x 0.18 m at 10, 15 and 20.
SPACINGS = {"deep": (0.05 / 3, 0.0125, 0.01),
            "shallow": (0.018, 0.012, 0.009)}
SHIPPED_DX = {"deep": 0.0125, "shallow": 0.012}
H_OVER_DX = (2.0, 2.5, 3.0)
KERNELS = ("wendland_c2", "cubic_spline")
DENSITIES = ("mass", "continuity")
COLUMNS = ("tank", "dx", "h_over_dx", "kernel", "density", "particles_per_depth", "particles",
           "steps", "wall_s", "T_linear", "T_fit", "error_fit", "error_crossings",
           "damping_ratio", "status")


def plan() -> list[tuple]:
    """(tank, dx, h_over_dx, kernel, density) in the order they run."""
    first, rest = [], {d: [] for d in DENSITIES}
    for tank in TANKS:
        for dx, hod, kernel, dens in itertools.product(SPACINGS[tank.key], H_OVER_DX, KERNELS,
                                                       DENSITIES):
            (first if dx == SHIPPED_DX[tank.key] else rest[dens]).append(
                (tank.key, dx, hod, kernel, dens))
    return first + [p for d in DENSITIES for p in rest[d]]


def _key(row) -> tuple:
    return (row[0], float(row[1]), float(row[2]), row[3], row[4])


def run_one(out: Path, tank_key: str, dx: float, hod: float, kernel: str, dens: str,
            extra: tuple[str, ...] = ()) -> dict:
    tank = next(t for t in TANKS if t.key == tank_key)
    run_dir = out / "runs" / f"{tank_key}_dx{dx:g}_h{hod:g}_{kernel}_{dens}"
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(cases_dir() / tank.case),
           "-o", str(run_dir), "--overwrite", "--threads", "1", "-q",
           "--set", f"particles.dx={dx!r}", "--set", f"particles.h_over_dx={hod!r}",
           "--set", f"particles.kernel={kernel}", "--set", f"particles.density={dens}"]
    cmd += [a for item in extra for a in ("--set", item)]
    row = {"tank": tank_key, "dx": dx, "h_over_dx": hod, "kernel": kernel, "density": dens,
           "particles_per_depth": round(tank.depth / dx, 2),
           "T_linear": linear_period(tank.length, tank.depth)}
    proc = subprocess.run(cmd, capture_output=True, text=True)
    info = {}
    if (run_dir / "run.json").exists():
        info = json.loads((run_dir / "run.json").read_text())
    row.update(particles=info.get("particles"), steps=info.get("steps"),
               wall_s=round(info.get("wall_time_s") or 0.0, 1))
    if proc.returncode != 0:
        row["status"] = f"failed ({proc.returncode}): " + (proc.stderr.strip().splitlines()
                                                           or ["?"])[-1][:120]
        return row
    t, s, _ = gauge_signals(run_dir / "probes.csv")
    m = measure(t, s, tank.length, tank.depth)
    row.update(T_fit=round(m.period, 5), error_fit=round(m.error, 5),
               error_crossings=round(m.error_crossings, 5),
               damping_ratio=round(m.damping_ratio, 5), status="ok")
    return row


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def latest(rows: list[dict]) -> list[dict]:
    """The last row of each run (a failed run tried again has two)."""
    out = {}
    for r in rows:
        out[_key([r[c] for c in COLUMNS[:5]])] = r
    return list(out.values())


def _run_dir(out: Path, r: dict) -> Path:
    return out / "runs" / (f"{r['tank']}_dx{float(r['dx']):g}_h{float(r['h_over_dx']):g}_"
                           f"{r['kernel']}_{r['density']}")


def run_seconds(out: Path, r: dict) -> float | None:
    """The run's time stepping alone (steps x ms_per_step total from its run.json): the wall
    time less the set-up and the compiling of a model combination's first run."""
    try:
        info = json.loads((_run_dir(out, r) / "run.json").read_text())
        return info["steps"] * info["ms_per_step"]["total"] / 1000.0
    except (OSError, KeyError, TypeError, ValueError):
        return None


def remeasure(out: Path, r: dict) -> dict | None:
    """The row's numbers measured again from its run's probes.csv with this module's code
    (None without it): the period errors, damping ratio, settled depth and the period error
    against linear theory at the settled depth."""
    tank = next(t for t in TANKS if t.key == r["tank"])
    try:
        t, s, level = gauge_signals(_run_dir(out, r) / "probes.csv")
    except (OSError, ValueError):
        return None
    m = measure(t, s, tank.length, tank.depth)
    h = settled_depth(t, level)
    return {"error_fit": m.error, "error_crossings": m.error_crossings,
            "damping_ratio": m.damping_ratio, "settled_depth": h,
            "error_settled": m.period / linear_period(tank.length, h) - 1.0}


def markdown(rows: list[dict], out: Path | None = None) -> str:
    """The study as a markdown table, remeasured from the runs where they are in `out`."""
    head = ("| tank | dx (per depth) | h_over_dx | kernel | density | period error (fit) | "
            "(crossings) | damping ratio | settled depth | error at it | wall s | "
            "stepping s |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    order = sorted(rows, key=lambda r: (r["tank"], -float(r["dx"]), r["kernel"],
                                        r["density"], float(r["h_over_dx"])))
    for r in order:
        if r["status"] != "ok":
            lines.append(f"| {r['tank']} | {r['dx']} | {r['h_over_dx']} | {r['kernel']} | "
                         f"{r['density']} | {r['status']} | | | | | {r['wall_s']} | |")
            continue
        run_s = run_seconds(out, r) if out is not None else None
        m = remeasure(out, r) if out is not None else None
        m = m or {k: float(r[k]) for k in ("error_fit", "error_crossings", "damping_ratio")}
        lines.append(f"| {r['tank']} | {float(r['dx']):.4g} ({float(r['particles_per_depth']):g})"
                     f" | {float(r['h_over_dx']):g} | {r['kernel']} | {r['density']} | "
                     f"{100 * m['error_fit']:+.2f} % | {100 * m['error_crossings']:+.2f} % | "
                     f"{m['damping_ratio']:.4f} | "
                     + (f"{m['settled_depth']:.4f} m | {100 * m['error_settled']:+.2f} % | "
                        if "settled_depth" in m else "| | ")
                     + f"{float(r['wall_s']):.0f} | "
                     + (f"{run_s:.0f} |" if run_s is not None else "|"))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/standing_wave_study"))
    ap.add_argument("--table", action="store_true", help="print study.csv as markdown")
    ap.add_argument("--limit", type=int, default=None, help="run at most this many")
    ap.add_argument("--set", dest="extra", action="append", default=[], metavar="KEY=VALUE",
                    help="a case override added to every run (repeatable), e.g. a density "
                    "diffusion term; give such a study its own --out")
    a = ap.parse_args(argv)
    path = a.out / "study.csv"
    if a.table:
        print(markdown(latest(read_rows(path)), a.out))
        return 0
    a.out.mkdir(parents=True, exist_ok=True)
    meta = a.out / "study.json"  # the overrides every run of this folder had
    if meta.exists() and json.loads(meta.read_text()).get("set") != a.extra:
        ap.error(f"{meta}: this study ran with --set {json.loads(meta.read_text())['set']}, "
                 f"not {a.extra}: give it another --out")
    meta.write_text(json.dumps({"set": a.extra}) + "\n")
    rows = read_rows(path)
    done = {_key([r[c] for c in COLUMNS[:5]]) for r in rows if r["status"] == "ok"}
    todo = [p for p in plan() if _key(p) not in done][:a.limit]
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        for p in todo:
            row = run_one(a.out, *p, extra=tuple(a.extra))
            w.writerow(row)
            f.flush()
            os.fsync(f.fileno())
            print(" ".join(f"{k}={row.get(k)}" for k in COLUMNS), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
