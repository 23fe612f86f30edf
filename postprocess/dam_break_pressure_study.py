#!/usr/bin/env python3
"""The dam-break wall-pressure study: cases/dam_break_buchner_2d.toml with other options,
each run measured as the validation benchmark measures it (sphcli/validation/
dam_break_pressure.py: each sensor's arrival and moving-averaged first peak against its
reference, De Courcy et al. 2024's converged 2D solution at S6-S160, Buchner 2002's
experiment at P1), into a markdown table and a plot.

    python postprocess/dam_break_pressure_study.py -o runs/pressure_study   # the 5 variants
    python postprocess/dam_break_pressure_study.py --dx 0.005 --end 1.11 \\
        --variant "shipped:" --variant "delta 0.05:density_diffusion.delta=0.05"

A --variant is LABEL:SET[,SET...], each SET a `--set KEY=VALUE` of the case (VALUE without
commas). Without --variant: the shipped model, the earlier defaults (collision walls, mass
summation, H = 2 dx), summation density, h_over_dx = 2, no-slip walls. The runs go one after
another (--threads each), into OUT/_work/; OUT/study.md holds the table, OUT/*.png the
curves.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sphcli.validation import dam_break_pressure as dbp
from sphcli.validation.common import Context, table


def parse_variant(text: str) -> tuple[str, tuple[str, ...]]:
    label, sep, sets = text.partition(":")
    if not sep or not label:
        raise SystemExit(f"--variant {text!r}: expected LABEL:SET[,SET...]")
    return label, tuple(s.strip() for s in sets.split(",") if s.strip())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", default="runs/dam_break_pressure_study",
                    help="output folder (default runs/dam_break_pressure_study)")
    ap.add_argument("--dx", type=float, default=0.01, help="particle spacing (default 0.01 m)")
    ap.add_argument("--end", type=float, default=1.11,
                    help="end time in s (default 1.11: t* = 4.5, past the first impact)")
    ap.add_argument("--threads", type=int, default=1, help="threads of each run (default 1)")
    ap.add_argument("--variant", action="append", default=[], metavar="LABEL:SETS",
                    help="a variant (repeatable; default: the four of the study)")
    args = ap.parse_args(argv)
    variants = dict(map(parse_variant, args.variant)) if args.variant else dict(dbp.VARIANTS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out, threads=args.threads, log=lambda s: print(s, file=sys.stderr))
    rows, _ = dbp.study(ctx, args.dx, args.end, variants)
    text = "\n\n".join([
        f"Dam-break wall pressure against De Courcy et al. (2024) and Buchner (2002): "
        f"dx = {args.dx:g} m "
        f"(H / {dbp.H / args.dx:.0f}), to t* = {float(dbp.t_star(args.end)):.2f}, "
        f"{args.threads} thread(s). Ratios run / reference (S6-S160: De Courcy et al. 2024, "
        f"P1: Buchner 2002, experiment's arrival t* = {dbp.arrival(*dbp.reference('P1')):.3f}); "
        f"the benchmark's bounds: arrival within 0.95-1.05, peak within 0.8-1.2 (not P1's).",
        table(dbp.STUDY_HEADER, rows)])
    (out / "study.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
