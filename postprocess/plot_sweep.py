#!/usr/bin/env python3
"""Plot a metric of a sphcli sweep against one of its parameters, one line per value of
another parameter.

    python postprocess/plot_sweep.py runs/STUDY/sweep.csv --x particles.dx \
        --y kinetic_energy_end --group particles.kernel -o sweep.png

Reads only the sweep's summary table (sweep.csv, written by `sphcli sweep`). A column may be
named by its full name or by a unique ending (`dx` for `particles.dx`). Several --y give
one panel each. Members that did not complete are left out (and counted in the title);
repeats of one point are averaged, with their range as an error bar.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

OK = ("completed", "stopped")


def read_table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def resolve(name: str, columns: list[str]) -> str:
    """A column by its name or a unique dotted ending (dx -> particles.dx)."""
    if name in columns:
        return name
    hits = [c for c in columns if c.endswith("." + name)]
    if len(hits) == 1:
        return hits[0]
    raise SystemExit(f"plot_sweep: no column {name!r}" + (f" (ambiguous: {', '.join(hits)})"
                     if hits else f" (columns: {', '.join(columns)})"))


def number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def series(rows, x: str, y: str, group: str | None) -> dict[str, list[tuple]]:
    """group value -> sorted [(x, mean y, min y, max y)] over the completed members."""
    points: dict[str, dict[float, list[float]]] = {}
    for row in rows:
        xv, yv = number(row[x]), number(row[y])
        if row["status"] not in OK or xv is None or yv is None:
            continue
        points.setdefault(row[group] if group else "", {}).setdefault(xv, []).append(yv)
    return {g: [(xv, sum(ys) / len(ys), min(ys), max(ys)) for xv, ys in sorted(pts.items())]
            for g, pts in points.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Plot a metric of a sphcli sweep (its sweep.csv) against a parameter, "
                    "one line per value of another parameter (PNG).")
    ap.add_argument("table", type=Path, help="sweep.csv of a sphcli sweep (or its folder)")
    ap.add_argument("--x", required=True, help="parameter on the x axis, e.g. particles.dx")
    ap.add_argument("--y", required=True, action="append",
                    help="metric(s) to plot, e.g. kinetic_energy_end (repeat for more panels)")
    ap.add_argument("--group", help="parameter whose values give one line each, "
                                    "e.g. particles.kernel")
    ap.add_argument("--logx", action="store_true", help="logarithmic x axis")
    ap.add_argument("--logy", action="store_true", help="logarithmic y axes")
    ap.add_argument("--title", help="figure title (default: the sweep folder's name)")
    ap.add_argument("-o", "--out", type=Path, default=Path("sweep.png"), help="output PNG")
    args = ap.parse_args(argv)

    path = args.table / "sweep.csv" if args.table.is_dir() else args.table
    rows = read_table(path)
    if not rows:
        raise SystemExit(f"plot_sweep: {path}: no members")
    columns = list(rows[0])
    x = resolve(args.x, columns)
    ys = [resolve(y, columns) for y in args.y]
    group = resolve(args.group, columns) if args.group else None

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, len(ys), figsize=(4.6 * len(ys), 3.8), squeeze=False,
                             constrained_layout=True)
    for ax, y in zip(axes[0], ys):
        for label, pts in series(rows, x, y, group).items():
            xs, mean, lo, hi = zip(*pts)
            err = [[m - a for m, a in zip(mean, lo)], [b - m for m, b in zip(mean, hi)]]
            ax.errorbar(xs, mean, yerr=err if any(map(any, err)) else None, marker="o",
                        capsize=3, label=f"{group.rsplit('.', 1)[-1]} = {label}" if group
                        else None)
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        if args.logx:  # ticks at the parameter's values, written plainly
            ax.set_xscale("log")
            ax.set_xticks(sorted({p[0] for pts in series(rows, x, y, group).values()
                                  for p in pts}))
            ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        if args.logy:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        if group:
            ax.legend(fontsize=8)
    bad = sum(r["status"] not in OK for r in rows)
    title = args.title or path.resolve().parent.name
    fig.suptitle(title + (f" ({bad} of {len(rows)} members not completed, left out)"
                          if bad else ""), fontsize=10)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
