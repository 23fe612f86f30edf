"""Run the benchmarks, write report.md and metrics.json.

Each benchmark (a module with NAME, TITLE and run(ctx) -> Result) runs in turn; one whose
module sets QUICK = False (a comparison that needs a resolution --quick cannot give, e.g. the
dam-break wall pressure) is left out of --quick runs unless named with --only; one that
cannot run (a missing reference file, a failed simulation) is reported as an error and the
others go on. metrics.json holds, per benchmark, its metrics, its bounds (with the reason
for each) and whether they hold; report.md a section per benchmark with its set-up, numbers
and plot.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sphcli import __version__
from sphcli.io.atomic import write_atomic
from sphcli.validation import (
    dam_break,
    dam_break_3d,
    dam_break_gate,
    dam_break_pressure,
    hydrostatic,
    standing_wave,
    taylor_green,
    viscous,
)
from sphcli.validation.common import Context, Result, ValidationError, table

# In report order. The 3D and gate benchmarks reuse the 2D runs of the first.
BENCHMARKS = {
    dam_break.NAME: dam_break,
    dam_break_3d.NAME: dam_break_3d,
    dam_break_gate.NAME: dam_break_gate,
    dam_break_pressure.NAME: dam_break_pressure,
    hydrostatic.NAME: hydrostatic,
    standing_wave.NAME: standing_wave,
    viscous.POISEUILLE.NAME: viscous.POISEUILLE,
    viscous.COUETTE.NAME: viscous.COUETTE,
    taylor_green.NAME: taylor_green,
}
METRICS_VERSION = 1


def in_quick(bench) -> bool:
    """Whether `sphcli validate --quick` (without --only) runs the benchmark."""
    return getattr(bench, "QUICK", True)


def quick_benchmarks() -> dict:
    """The benchmarks of a --quick suite, in report order."""
    return {n: b for n, b in BENCHMARKS.items() if in_quick(b)}


@dataclass
class Outcome:
    name: str
    title: str
    wall_s: float
    result: Result | None
    error: str | None

    @property
    def passed(self) -> bool:
        return self.result is not None and self.result.passed


@dataclass
class Suite:
    out: Path
    quick: bool
    threads: int
    outcomes: list[Outcome]
    wall_s: float
    started: str
    commit: str | None = None
    only: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return all(o.passed for o in self.outcomes)


def source_commit() -> str | None:
    """The git commit of the checkout the package runs from, '-dirty' with uncommitted
    changes to tracked files (None outside a checkout)."""
    import subprocess

    try:
        proc = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=7"],
                              capture_output=True,
                              text=True, timeout=10, cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() or None if proc.returncode == 0 else None


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


def metrics_json(suite: Suite) -> dict:
    """The machine-readable summary: one entry per benchmark."""
    entries = {}
    for o in suite.outcomes:
        e = {"title": o.title, "wall_time_s": round(o.wall_s, 2), "passed": o.passed,
             "error": o.error, "metrics": {}, "bounds": {}, "plots": [], "runs": {}}
        if o.result is not None:
            r = o.result
            e["metrics"] = {k: _finite(v) for k, v in r.metrics.items()}
            e["bounds"] = {b.metric: {"min": b.lo, "max": b.hi, "value": _finite(v),
                                      "passed": ok, "why": b.why}
                           for b, v, ok in r.checks()}
            e["plots"] = r.plots
        entries[o.name] = e
    return {"version": METRICS_VERSION, "sphcli_version": __version__,
            "commit": suite.commit, "quick": suite.quick,
            "threads": suite.threads, "started": suite.started,
            "wall_time_s": round(suite.wall_s, 1), "passed": suite.passed,
            "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or
                        platform.machine(), "python": platform.python_version()},
            "benchmarks": entries}


def _value(v) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.4g}"


def report_md(suite: Suite, runs: dict) -> str:
    mode = "quick (`--quick`: coarse, short runs)" if suite.quick else "full"
    cmd = "sphcli validate" + (" --quick" if suite.quick else "") + \
        f" --out {suite.out.name} --threads {suite.threads}" + \
        "".join(f" --only {n}" for n in suite.only)
    lines = [
        "# sphcli validation report", "",
        f"`{cmd}` (sphcli {__version__}"
        + (f", commit {suite.commit}" if suite.commit else "")
        + f", {mode}), started {suite.started}; "
        f"{os.cpu_count()} CPUs, {suite.threads} thread(s) per run, runs one after another. "
        f"**Wall time {suite.wall_s / 60:.1f} min** ({suite.wall_s:.0f} s). "
        f"Machine-readable numbers and bounds: `metrics.json`.", "",
        table(["benchmark", "bounds held", "wall time"],
              [[f"[{o.title}](#{_anchor(o.title)})",
                (f"{sum(ok for *_, ok in o.result.checks())} / {len(o.result.bounds)}"
                 if o.result else f"error: {o.error}"),
                f"{o.wall_s:.0f} s"] for o in suite.outcomes]),
    ]
    for o in suite.outcomes:
        lines += ["", f"## {o.title}", ""]
        if o.result is None:
            lines += [f"Not run: {o.error}"]
            continue
        lines += [o.result.body, "", "Bounds (each from the physics; `metrics.json` has them "
                                     "too):", ""]
        lines += [table(["metric", "value", "bound", "held", "why"],
                        [[f"`{b.metric}`", _value(v), b.text(), "yes" if ok else "**NO**", b.why]
                         for b, v, ok in o.result.checks()])]
        recs = [runs[n] for n in o.result.runs if n in runs]
        if recs:
            lines += ["", "Runs: " + "; ".join(
                f"`{r.name}` {r.particles} particles, {r.steps} steps, {r.wall_s:.0f} s"
                for r in recs) + "."]
    return "\n".join(lines) + "\n"


def _anchor(title: str) -> str:
    """GitHub's heading anchor."""
    keep = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return keep.replace(" ", "-")


REPORT_FILES = ("report.md", "metrics.json")


def run_suite(out: Path, *, quick: bool = False, threads: int = 1,
              only: tuple[str, ...] = (), log: Callable[[str], None] = lambda s: None,
              overwrite: bool = False) -> Suite:
    """Run the benchmarks (all, or those named in `only`) into `out`. An earlier report in
    `out` is refused (ValidationError, before anything runs) unless `overwrite`; it is
    replaced only when the new one is complete (atomic writes)."""
    unknown = [n for n in only if n not in BENCHMARKS]
    if unknown:
        raise ValidationError(f"unknown benchmark {unknown[0]!r} (allowed: "
                              f"{', '.join(BENCHMARKS)})")
    out = Path(out)
    earlier = [out / f for f in REPORT_FILES if (out / f).exists()]
    if earlier and not overwrite:
        raise ValidationError(f"{earlier[0]}: an earlier validation's report is there (not "
                              f"replaced); give --overwrite to replace it, or another --out")
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out, quick=quick, threads=threads, log=log)
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    commit = source_commit()  # before this run rewrites any tracked report
    t0 = time.perf_counter()
    outcomes = []
    for name, bench in BENCHMARKS.items():
        if only and name not in only:
            continue
        if quick and not only and not in_quick(bench):
            log(f"{name}: not in --quick (full suite only)")
            continue
        log(f"{name}: {bench.TITLE}")
        t1 = time.perf_counter()
        result, error = None, None
        try:
            result = bench.run(ctx)
        except ValidationError as e:
            error = str(e)
        except Exception as e:  # noqa: BLE001 - one broken benchmark must not hide the rest
            error = f"{type(e).__name__}: {e}"
            log(traceback.format_exc())
        wall = time.perf_counter() - t1
        outcomes.append(Outcome(name, bench.TITLE, wall, result, error))
        if result is not None:
            failed = [b.metric for b, _, ok in result.checks() if not ok]
            log(f"  {len(result.bounds) - len(failed)} / {len(result.bounds)} bounds held"
                + (f"; outside: {', '.join(failed)}" if failed else "") + f" ({wall:.0f} s)")
        else:
            log(f"  error: {error}")
    suite = Suite(out, quick, threads, outcomes, time.perf_counter() - t0, started, commit,
                  tuple(only))
    write_atomic(out / "metrics.json", json.dumps(metrics_json(suite), indent=2,
                                                  allow_nan=False) + "\n")
    write_atomic(out / "report.md", report_md(suite, ctx.runs))
    return suite
