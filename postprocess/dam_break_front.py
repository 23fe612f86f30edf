#!/usr/bin/env python3
"""Plot the 2D dam break of one or more sphcli runs against Martin & Moyce (1952).

    python postprocess/dam_break_front.py RUN_DIR [RUN_DIR ...] -o dam_break.png

Left: surge front Z = x_front / a against T = t sqrt(2 g / a), with the experiment and the
shallow-water (Ritter) bound Z = 1 + 2T. Right: residual column height H = eta / (2 a)
against tau = t sqrt(g / a). Each run is read from its directory only: particles.vtkhdf for
the frames and run.json or case.toml for the spacing dx (the legend shows dx). The column
width a (1 m in cases/dam_break_2d.toml) and g are options.

Experimental data: Martin, J. C. & Moyce, W. J. (1952), Phil. Trans. R. Soc. A 244, 312-324,
doi:10.1098/rsta.1952.0006, Tables 2 and 6 (n^2 = 2), as shipped in sphcli/data/reference/
(its README.md gives the sources). A missing reference file is an error.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sphcli.model import DEFAULT_G
from sphcli.validation.analytic import FRONT_CSV, HEIGHT_CSV, reference_dir

REFERENCE = reference_dir()


def read_reference(path: Path) -> np.ndarray:
    """The two columns of a reference CSV as an (n, 2) array (FileNotFoundError if absent)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: reference data not found")
    from sphcli.analysis import read_csv_columns

    return np.column_stack(list(read_csv_columns(path).values())[:2])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Surge front and column height of sphcli dam-break runs against "
                    "Martin & Moyce (1952) and the Ritter bound (two-panel PNG).")
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR", help="sphcli run directories")
    ap.add_argument("-o", "--out", default="dam_break_front.png", help="output PNG file")
    ap.add_argument("--width", type=float, default=1.0,
                    help="column width a in m (default 1, as in cases/dam_break_2d.toml)")
    ap.add_argument("--g", type=float, default=DEFAULT_G,
                    help=f"gravity in m/s^2 (default {DEFAULT_G:g}, sphcli's default)")
    ap.add_argument("--reference", type=Path, default=REFERENCE,
                    help=f"folder with {FRONT_CSV} and {HEIGHT_CSV} (default: {REFERENCE})")
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphcli.analysis import dam_break_series, run_dx

    a, g = args.width, args.g
    fig, (ax_z, ax_h) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    t_max, z_max = 0.0, 1.0
    for run in args.runs:
        run = Path(run)
        if not (run / "particles.vtkhdf").is_file():
            print(f"dam_break_front: error: {run}: no particles.vtkhdf (not a sphcli run "
                  f"directory, or run without the vtkhdf format)", file=sys.stderr)
            return 2
        try:
            dx = run_dx(run)
        except Exception as e:  # noqa: BLE001 - report any unreadable run in one line
            print(f"dam_break_front: error: {e}", file=sys.stderr)
            return 2
        s = dam_break_series(run, dx)
        label = f"{run.name} (dx = {dx:g} m)"
        T = s.times * np.sqrt(2.0 * g / a)
        ax_z.plot(T, s.front / a, "-", lw=1.5, label=label)
        ax_h.plot(s.times * np.sqrt(g / a), s.height / (2.0 * a), "-", lw=1.5, label=label)
        t_max = max(t_max, float(s.times[-1]) if s.times.size else 0.0)
        z_max = max(z_max, float(s.front.max() / a) if s.front.size else 1.0)

    try:
        front = read_reference(args.reference / FRONT_CSV)
        height = read_reference(args.reference / HEIGHT_CSV)
    except FileNotFoundError as e:
        print(f"dam_break_front: error: {e}", file=sys.stderr)
        return 2
    exp = "Martin & Moyce (1952), $n^2 = 2$"
    ax_z.plot(front[:, 0], front[:, 1], "ko", mfc="none", label=exp)
    z_max = max(z_max, float(front[:, 1].max()))
    ax_h.plot(height[:, 0], height[:, 1], "ko", mfc="none", label=exp)
    T_max = max(t_max * np.sqrt(2.0 * g / a), front[-1, 0])
    T = np.linspace(0.0, T_max, 50)
    ax_z.plot(T, 1.0 + 2.0 * T, "k--", lw=1, label="Ritter (shallow water): $Z = 1 + 2T$")
    ax_z.set(xlabel=r"$T = t\,\sqrt{2g/a}$", ylabel=r"$Z = x_{front}/a$", title="Surge front",
             xlim=(0.0, T_max), ylim=(1.0, 1.15 * z_max))
    ax_h.set(xlabel=r"$\tau = t\,\sqrt{g/a}$", ylabel=r"$H = \eta / (2a)$",
             title="Column height at the wall", ylim=(0.0, 1.05))
    for ax in (ax_z, ax_h):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
