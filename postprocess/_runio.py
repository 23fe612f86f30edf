"""What the postprocess/ scripts share: a sphcli run directory read back (sphcli.io.rundir's
Run, re-exported here) and small CLI helpers.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

# The run-directory reader is sphcli's own (sphcli info and the validation use it too).
from sphcli.io.rundir import VTKHDF, Frame, Run, RunError, field_values  # noqa: F401


def parse_vector(text: str, n: int | tuple[int, ...], what: str) -> np.ndarray:
    """'x,y[,z]' -> float array, with n (or one of n) components."""
    try:
        v = np.array([float(s) for s in text.split(",")], dtype=np.float64)
    except ValueError:
        raise RunError(f"{what} {text!r}: expected comma-separated numbers") from None
    allowed = (n,) if isinstance(n, int) else n
    if v.size not in allowed:
        raise RunError(f"{what} {text!r}: expected {' or '.join(map(str, allowed))} components")
    return v


def use_agg():
    """matplotlib.pyplot with the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, axes=(), dpi: int = 110) -> Path:
    """Grid and legend on each of axes, then the figure to path (folders made); prints it."""
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    print(path)
    return path


def run_main(prog: str, main, argv=None) -> int:
    """Call main(argv); a RunError becomes one line on stderr and exit code 2."""
    try:
        return main(argv)
    except RunError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
