"""What every benchmark of the suite shares: running a shipped case, the result it hands back
(metrics, their bounds, tables, plots), and the plotting set-up.

A benchmark is a function ``run(ctx: Context) -> Result``. It runs its case(s) through the
normal run path (``sphcli.simulation.run_case`` on the case file plus ``--set`` overrides,
exactly what ``sphcli run CASE --set ...`` does), reads the run directories back and measures.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

WORK = "_work"  # run directories, below the output folder (ignored by git)


class ValidationError(Exception):
    """A benchmark could not be set up (a case file missing, a run failed)."""


def cases_dir() -> Path:
    """The cases shipped in the package (sphcli/data/cases/), never a cases/ folder of the
    working directory: the suite's bounds belong to those exact files."""
    from sphcli import data

    try:
        return data.cases_dir()
    except data.MissingDataError as e:
        raise ValidationError(str(e)) from e


@dataclass
class RunRecord:
    name: str
    case: str  # case file name in cases/
    overrides: tuple[str, ...]
    run_dir: Path
    wall_s: float
    particles: int
    steps: int


@dataclass
class Context:
    """Where a benchmark writes and how it runs cases. Runs are kept for the whole suite by
    name, so a benchmark may reuse another's run (the 3D dam break its 2D twin)."""

    out: Path
    quick: bool = False
    threads: int = 1
    log: Callable[[str], None] = lambda s: None
    runs: dict[str, RunRecord] = field(default_factory=dict)

    @property
    def work(self) -> Path:
        return self.out / WORK

    def run(self, name: str, case: str, *overrides: str) -> Path:
        """Run cases/<case> with the overrides (KEY=VALUE, as `sphcli run --set`) into
        <out>/_work/<name>, replacing an earlier result; once per name and suite."""
        from sphcli.case import CaseError, load_case
        from sphcli.simulation import run_case
        from sphcli.solver import BlowUp

        if name in self.runs:
            if self.runs[name].overrides != tuple(overrides) or self.runs[name].case != case:
                raise ValidationError(f"run {name!r} requested twice with other settings")
            return self.runs[name].run_dir
        path = cases_dir() / case
        run_dir = self.work / name
        sets = " ".join(f"--set {o}" for o in overrides)
        self.log(f"  run {name}: sphcli run cases/{case} {sets} --threads {self.threads}")
        t0 = time.perf_counter()
        try:
            c = load_case(path, tuple(overrides))
            res = run_case(c, run_dir, threads=self.threads, overwrite=True, source=str(path))
        except (CaseError, ValueError, BlowUp) as e:
            raise ValidationError(f"run {name} (cases/{case} {sets}): {e}") from e
        wall = time.perf_counter() - t0
        self.runs[name] = RunRecord(name, case, tuple(overrides), run_dir, wall, res.particles,
                                    res.steps)
        self.log(f"    {res.particles} particles, {res.steps} steps, {wall:.1f} s")
        return run_dir


@dataclass
class Bound:
    """A metric's allowed range and the physics that sets it."""

    metric: str
    lo: float | None
    hi: float | None
    why: str

    def check(self, value: float) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return (self.lo is None or value >= self.lo) and (self.hi is None or value <= self.hi)

    def text(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"{self.lo:g} to {self.hi:g}"
        return f">= {self.lo:g}" if self.lo is not None else f"<= {self.hi:g}"


@dataclass
class Result:
    """What a benchmark measured. `metrics` is flat (name -> number); `bounds` name some of
    them; `body` is the report section's markdown (set-up, tables) without its heading."""

    name: str
    title: str
    body: str
    metrics: dict[str, float]
    bounds: list[Bound]
    plots: list[str]
    runs: list[str]

    def checks(self) -> list[tuple[Bound, float | None, bool]]:
        out = []
        for b in self.bounds:
            v = self.metrics.get(b.metric)
            out.append((b, v, b.check(v)))
        return out

    @property
    def passed(self) -> bool:
        return all(ok for _, _, ok in self.checks())


# --- helpers for measurements ----------------------------------------------------------------
def pyplot():
    """matplotlib.pyplot on the Agg backend (no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_plot(fig, ctx: Context, name: str, axes=()) -> str:
    """Grid and legend on the axes, the figure to <out>/<name>.png (small: 90 dpi); returns
    the file name."""
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    path = ctx.out / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name


def frame_at(frames, t: float, tol: float = 1e-9) -> int:
    """Index of the frame at time t (exactly: the runs hit their output times)."""
    k = int(np.argmin(np.abs(frames.times - t)))
    if abs(frames.times[k] - t) > tol * max(1.0, abs(t)):
        raise ValidationError(f"no frame at t = {t:g} (nearest {frames.times[k]:g})")
    return k


def table(header: list[str], rows: list[list]) -> str:
    """A markdown table; floats as given (format them before). A '|' in a cell (|v|) is
    escaped so that it does not end the cell."""
    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def pct(x: float, digits: int = 2) -> str:
    """A relative number as a signed percentage."""
    return f"{100.0 * x:+.{digits}f} %"
