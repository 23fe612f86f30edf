"""Convergence study of the standing wave's period (sphcli.validation.standing_wave) over
the particle spacing dx, h_over_dx (2, 3), the walls (collision walls, or three layers of
boundary particles with free slip) and the density form (summation `mass`, or `continuity`
with density diffusion), wendland_c2, for the deep and the shallow tank: the period error
against linear theory (read off the fluid's horizontal momentum, the gauges as a check), the
damping ratio and the wall time of each run (`sphcli run --threads 1`, one at a time).

    python -m sphcli.validation.standing_wave_study --out runs/standing_wave_study
    python -m sphcli.validation.standing_wave_study --out runs/standing_wave_study --table
    python -m sphcli.validation.standing_wave_study --out runs/study_x --set KEY=VALUE ...

Rows are appended to OUT/study.csv as runs finish; a rerun skips the rows already there (so
an interrupted study goes on where it stopped; a failed run is tried again, and `--table`
shows a run's last row). The runs come in order of what they tell most: first every model
at each tank's coarsest spacing, then the finer ones, the shipped model first. `--table`
prints the markdown table of study.csv (docs/convergence.md).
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
    momentum_signal,
    settled_depth,
)

# Each divides the tank's length and depth (no block rounding): deep 0.5 x 0.35 m at 28 and
# 56 particles per depth, shallow 1.08 x 0.18 m at 15, 20, 30 and 50.
SPACINGS = {"deep": (0.0125, 0.00625),
            "shallow": (0.012, 0.009, 0.006, 0.0036)}
SHIPPED_DX = {"deep": 0.0125, "shallow": 0.0036}
H_OVER_DX = (3.0, 2.0)
WALLS = ("particles", "collision")
DENSITIES = ("continuity", "mass")
SHIPPED = (3.0, "particles", "continuity")
# The overrides of each choice (the shipped cases have particles walls, continuity density
# with diffusion): collision walls drop the layers; summation drops the diffusion, which
# needs continuity's d rho / dt.
WALL_SETS = {"particles": ("container.boundary_layers=3", 'container.slip="free"'),
             "collision": ("container.boundary_layers=0", 'container.slip="no"')}
DENSITY_SETS = {"continuity": ('particles.density="continuity"',
                               "density_diffusion.enabled=true"),
                "mass": ('particles.density="mass"', "density_diffusion.enabled=false")}
COLUMNS = ("tank", "dx", "h_over_dx", "walls", "density", "particles_per_depth", "particles",
           "steps", "wall_s", "T_linear", "T_fit", "error_fit", "error_crossings",
           "error_gauges", "damping_ratio", "status")


def plan() -> list[tuple]:
    """(tank, dx, h_over_dx, walls, density) in the order they run: each tank's spacings from
    the coarsest, the shipped model first at each."""
    out = []
    for tank in TANKS:
        for dx in sorted(SPACINGS[tank.key], reverse=True):
            models = sorted(itertools.product(H_OVER_DX, WALLS, DENSITIES),
                            key=lambda m: m != SHIPPED)
            out += [(tank.key, dx, *m) for m in models]
    return out


def _key(row) -> tuple:
    return (row[0], float(row[1]), float(row[2]), row[3], row[4])


def overrides(dx: float, hod: float, walls: str, dens: str) -> tuple[str, ...]:
    """The --set strings of one run of the study."""
    return (f"particles.dx={dx!r}", f"particles.h_over_dx={hod!r}", *WALL_SETS[walls],
            *DENSITY_SETS[dens])


def run_one(out: Path, tank_key: str, dx: float, hod: float, walls: str, dens: str,
            extra: tuple[str, ...] = ()) -> dict:
    tank = next(t for t in TANKS if t.key == tank_key)
    run_dir = out / "runs" / f"{tank_key}_dx{dx:g}_h{hod:g}_{walls}_{dens}"
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(cases_dir() / tank.case),
           "-o", str(run_dir), "--overwrite", "--threads", "1", "-q"]
    cmd += [a for item in (*overrides(dx, hod, walls, dens), *extra) for a in ("--set", item)]
    row = {"tank": tank_key, "dx": dx, "h_over_dx": hod, "walls": walls, "density": dens,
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
    m = remeasure(out, row)
    row.update(T_fit=round(m["period"], 5), error_fit=round(m["error_fit"], 5),
               error_crossings=round(m["error_crossings"], 5),
               error_gauges=round(m["error_gauges"], 5),
               damping_ratio=round(m["damping_ratio"], 5), status="ok")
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
                           f"{r['walls']}_{r['density']}")


def run_seconds(out: Path, r: dict) -> float | None:
    """The run's time stepping alone (steps x ms_per_step total from its run.json): the wall
    time less the set-up and the compiling of a model combination's first run."""
    try:
        info = json.loads((_run_dir(out, r) / "run.json").read_text())
        return info["steps"] * info["ms_per_step"]["total"] / 1000.0
    except (OSError, KeyError, TypeError, ValueError):
        return None


def remeasure(out: Path, r: dict) -> dict | None:
    """The row's numbers measured again from its run (diagnostics.csv and probes.csv) with
    this module's code (None without them): the period errors of the momentum (fit and
    crossings) and of the gauges, the damping ratio, the settled depth and the period error
    against linear theory at it."""
    tank = next(t for t in TANKS if t.key == r["tank"])
    try:
        t, s = momentum_signal(_run_dir(out, r) / "diagnostics.csv")
        tg, sg, level = gauge_signals(_run_dir(out, r) / "probes.csv")
    except (OSError, ValueError):
        return None
    m = measure(t, s, tank.length, tank.depth)
    mg = measure(tg, sg, tank.length, tank.depth)
    h = settled_depth(tg, level)
    return {"period": m.period, "error_fit": m.error, "error_crossings": m.error_crossings,
            "error_gauges": mg.error, "damping_ratio": m.damping_ratio, "settled_depth": h,
            "error_settled": m.period / linear_period(tank.length, h) - 1.0}


def markdown(rows: list[dict], out: Path | None = None) -> str:
    """The study as a markdown table, remeasured from the runs where they are in `out`."""
    head = ("| tank | dx (per depth) | h_over_dx | walls | density | period error (fit) | "
            "(crossings) | (gauges) | damping ratio | settled depth | error at it | wall s | "
            "stepping s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    order = sorted(rows, key=lambda r: (r["tank"], -float(r["dx"]), r["walls"],
                                        r["density"], float(r["h_over_dx"])))
    for r in order:
        if r["status"] != "ok":
            lines.append(f"| {r['tank']} | {r['dx']} | {r['h_over_dx']} | {r['walls']} | "
                         f"{r['density']} | {r['status']} | | | | | | {r['wall_s']} | |")
            continue
        run_s = run_seconds(out, r) if out is not None else None
        m = remeasure(out, r) if out is not None else None
        m = m or {k: float(r[k]) for k in ("error_fit", "error_crossings", "error_gauges",
                                            "damping_ratio")}
        lines.append(f"| {r['tank']} | {float(r['dx']):.4g} ({float(r['particles_per_depth']):g})"
                     f" | {float(r['h_over_dx']):g} | {r['walls']} | {r['density']} | "
                     f"{100 * m['error_fit']:+.2f} % | {100 * m['error_crossings']:+.2f} % | "
                     f"{100 * m['error_gauges']:+.2f} % | {m['damping_ratio']:.4f} | "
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
