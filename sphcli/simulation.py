"""The run loop: a case in, a run directory out.

Owns the schedules (frames every output.every of simulated time, hit exactly), the
callbacks (writers, diagnostics, progress) and the stop conditions (end time, max steps,
Ctrl-C/SIGTERM, a non-finite state). Every finished frame is on disk before the next step,
so an interrupted or crashed run keeps what it wrote; run.json says how it ended.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from sphcli import __version__
from sphcli.case import Case, case_to_toml
from sphcli.diagnostics import diagnostics_columns, frame_diagnostics
from sphcli.io import WRITERS, DiagnosticsCSV, output_note
from sphcli.model import Model, derive
from sphcli.solver import PHASES, BlowUp, Solver
from sphcli.io.bodies import BodiesWriter
from sphcli.probes import ProbeSampler
from sphcli.state import initial_state

# What sphcli writes into a run directory: only these are removed by --overwrite.
RUN_FILES = ("case.toml", "run.json", "diagnostics.csv", "particles.vtkhdf", "particles.pvd",
             "vtu", "bodies.csv", "bodies.h5", "bodies", "probes.csv", "export")


class OutputExists(Exception):
    """The run directory holds results and --overwrite was not given."""


class Interrupted(Exception):
    """Ctrl-C or SIGTERM stopped the run; the frames written so far are intact."""


def versions() -> dict[str, str]:
    return {"sphcli": __version__, "numba": numba.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse to touch earlier results unless asked; with overwrite remove only our files."""
    if run_dir.exists():
        if not run_dir.is_dir():
            raise OutputExists(f"{run_dir}: exists and is not a directory")
        ours = [run_dir / f for f in RUN_FILES if (run_dir / f).exists()]
        if ours and not overwrite:
            raise OutputExists(f"{run_dir}: holds results of an earlier run "
                               f"(use --overwrite to replace them, or -o to choose another)")
        for p in ours:
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    run_dir.mkdir(parents=True, exist_ok=True)


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float) + "\n")
    os.replace(tmp, path)


class Progress:
    """One line on stderr: simulated time, steps/s, ETA. Redrawn at most 4 times a second."""

    def __init__(self, t_end: float, enabled: bool):
        self.t_end = t_end
        self.enabled = enabled
        self.restart(0.0, 0)

    def restart(self, t: float, steps: int) -> None:
        """Measure rates and the ETA from here (after setup and compilation)."""
        self.start = time.perf_counter()
        self.t0 = t
        self.steps0 = steps
        self.last = 0.0

    def update(self, t: float, steps: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < 0.25:
            return
        self.last = now
        el = now - self.start
        frac = min(t / self.t_end, 1.0)
        done = (t - self.t0) / (self.t_end - self.t0) if self.t_end > self.t0 else 1.0
        eta = el * (1.0 - done) / done if done > 0 else math.inf
        steps -= self.steps0
        bar = "#" * int(24 * frac)
        eta_s = "--:--:--" if not math.isfinite(eta) else str(_dt.timedelta(seconds=int(eta)))
        sys.stderr.write(f"\r t {t:9.4f}/{self.t_end:g} s [{bar:<24}] {100 * frac:5.1f}%  "
                         f"{steps / el if el > 0 else 0:7.1f} steps/s  ETA {eta_s} ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


@dataclass
class RunResult:
    run_dir: Path
    status: str
    steps: int
    frames: int
    t: float
    wall_s: float
    particles: int
    particle_steps_per_s: float


class _StopRequest:
    """SIGINT/SIGTERM handlers for the duration of a run.

    The first signal only sets the flag: the run loop stops at the next step boundary (a
    step is short) or after the frame being written. Raising from the handler instead can
    land inside numba's runtime, which calls back into Python (e.g. to unpickle constants):
    the exception then surfaces as a SystemError from the kernel, not a clean stop. A
    second signal raises KeyboardInterrupt at once (e.g. to stop a long compilation).
    After the run ends (armed False) signals are ignored so that run.json is always
    written. Installed only in the main thread (Python allows signal handlers nowhere else).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: int | None = None
        self.count = 0
        self.armed = True  # False once the run is winding down
        self._old: dict[int, object] = {}

    def _handle(self, signum, frame):
        self.count += 1
        if self.signum is None:
            self.signum = signum
        if self.armed and self.count > 1:
            raise KeyboardInterrupt

    def __bool__(self) -> bool:
        return self.signum is not None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


def run_case(case: Case, run_dir: Path, *, threads: int, overwrite: bool = False,
             progress: bool = False, log: Callable[[str], None] = lambda s: None,
             source: str = "") -> RunResult:
    """Run a validated case into run_dir. Raises OutputExists before writing anything,
    Interrupted after a clean stop (SIGINT/SIGTERM; run.json says "interrupted"), BlowUp if
    the state became non-finite (run.json says "failed: ...")."""
    model: Model = derive(case)  # may raise ValueError: before any output is touched
    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads = {threads}: allowed 1 to {numba.config.NUMBA_NUM_THREADS} "
                         f"on this machine")
    prepare_run_dir(run_dir, overwrite)
    (run_dir / "case.toml").write_text(case_to_toml(case))
    init = initial_state(case, model.bodies)
    pos, vel, kind = init.pos, init.vel, init.kind
    n = pos.shape[1]
    info = {
        "case": case.meta.name, "case_file": source, "description": case.meta.description,
        "versions": versions(), "threads": threads, "particles": n,
        "dimension": model.dim, "dx": model.dx, "H": model.H, "c0": model.c0,
        "mass": model.mass, "output_every": case.output.every,
        "output_formats": list(case.output.formats), "command": sys.argv,
        "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "status": "running",
    }
    _write_json(run_dir / "run.json", info)
    attrs = {"case": case.meta.name, "sphcli_version": __version__, "threads": str(threads),
             "numba_version": numba.__version__}
    writers = [WRITERS[f](run_dir, model.dim, attrs, compression=case.output.compression)
               for f in case.output.formats]
    diag = DiagnosticsCSV(run_dir / "diagnostics.csv", diagnostics_columns(model.dim))
    log(f"sphcli {__version__}: {case.meta.name}: {n} particles ({model.dim}D), "
        f"dx = {model.dx:g} m, H = {model.H:g} m, c0 = {model.c0:.4g} m/s, threads = {threads}")
    log(output_note(case.output.formats, run_dir))
    for name, count in init.removed.items():
        log(f"body {name}: {count} fluid particles in or within dx/2 of its solid were left out")
    body_writer = None
    probes = None
    probe_every = case.output.probe_every or case.output.every

    t_end = case.time.end
    every = case.output.every
    max_steps = case.time.max_steps
    bar = Progress(t_end, progress)
    frames = 0
    last_frame_t = math.nan
    timers = {"output": 0.0}
    wall0 = time.perf_counter()
    setup_s = math.nan  # wall time to the first frame: compilation / cache loading
    solver = None

    def write_frame():
        _write_frame()
        if stop:  # a signal came while writing: stop now that the frame is complete
            raise KeyboardInterrupt

    def _write_frame():
        nonlocal frames, last_frame_t
        t0 = time.perf_counter()
        d = frame_diagnostics(solver.pos, solver.vel, solver.rho, solver.kind, model.mass,
                              model.gravity, model.rho0)
        points, fields = solver.frame()
        for w in writers:
            w.write(solver.t, solver.steps, points, fields)
        if body_writer is not None:
            body_writer.write(solver.t, solver.steps)
        diag.write({"time": solver.t, "step": solver.steps, "dt": solver.dt, **d,
                    "penetrations": solver.penetrations,
                    "wall_time": time.perf_counter() - wall0})
        frames += 1
        last_frame_t = solver.t
        timers["output"] += time.perf_counter() - t0

    status = "completed"
    with _StopRequest() as stop:
        try:
            solver = Solver(model, pos, vel, kind, threads=threads, integrator=case.time.integrator,
                            cfl=case.time.cfl, force=case.time.force,
                            viscous=case.time.viscous, dt_fixed=case.time.dt,
                            body_of=init.body_of)
            if solver.bodies is not None and case.bodies:
                body_writer = BodiesWriter(run_dir, solver.bodies, model.dim, attrs)
            if case.probes:
                probes = ProbeSampler(case, model, run_dir)
            solver.compute()
            write_frame()
            k_probe = 0  # the next probe sample is at k_probe * probe_every (hit exactly)

            def sample_probes():
                # compute() is what the next step would do first: it reuses it, so the probe
                # reads the pressures of the positions it samples at no extra cost.
                nonlocal k_probe
                if probes is None or solver.t < k_probe * probe_every:
                    return
                t0 = time.perf_counter()
                solver.compute()
                probes.sample(solver.t, solver.steps, solver.pos, solver.vel, solver.rho,
                              solver.p, solver.kind)
                while k_probe * probe_every <= solver.t:
                    k_probe += 1
                timers["output"] += time.perf_counter() - t0

            sample_probes()
            # Everything up to the first frame (compiling or loading the kernels) is setup.
            setup_s = time.perf_counter() - wall0
            timers["output"] = 0.0
            solver.timers = dict.fromkeys(PHASES, 0.0)
            bar.restart(solver.t, solver.steps)
            k_out = 1
            while solver.t < t_end * (1 - 1e-12):
                if stop:
                    raise KeyboardInterrupt
                if max_steps and solver.steps >= max_steps:
                    status = "stopped at time.max_steps"
                    break
                frame_t = min(k_out * every, t_end)
                target = min(frame_t, k_probe * probe_every) if probes else frame_t
                solver.step(dt_max=target - solver.t)
                if target - solver.t <= 1e-9 * max(every, solver.dt):
                    solver.t = target  # snap: output and probe times are hit exactly
                    if target == frame_t:
                        solver.compute()
                        write_frame()
                        k_out += 1
                sample_probes()
                bar.update(solver.t, solver.steps)
            if solver.t != last_frame_t:  # stopped between output times (max_steps)
                solver.compute()
                write_frame()
        except KeyboardInterrupt:
            status = "interrupted"
        except BlowUp as e:
            status = f"failed: {e}"
        except BaseException as e:  # a bug or an I/O error: record it, then let it through
            status = f"failed: {type(e).__name__}: {e}"
            raise
        finally:
            stop.armed = False
            t_now = solver.t if solver is not None else 0.0
            n_steps = solver.steps if solver is not None else 0
            bar.update(t_now, n_steps, force=True)
            bar.close()
            diag.close()
            for w in writers:
                w.close()
            if body_writer is not None:
                body_writer.close()
            if probes is not None:
                probes.close()
            wall = time.perf_counter() - wall0
            stepping = wall - setup_s if math.isfinite(setup_s) else wall
            psps = n * n_steps / stepping if stepping > 0 else 0.0
            per = 1e3 / max(n_steps, 1)
            phase_ms = {p: per * (solver.timers[p] if solver is not None else 0.0)
                        for p in PHASES}
            info.update({
                "status": status, "steps": n_steps, "frames": frames, "t_end": t_now,
                "wall_time_s": wall, "setup_time_s": setup_s if math.isfinite(setup_s) else None,
                "particle_steps_per_s": psps,
                # Per step over the stepping (setup excluded); total = stepping wall time.
                "ms_per_step": {**phase_ms, "output": per * timers["output"],
                                "total": per * stepping},
                "output_fraction": timers["output"] / stepping if stepping > 0 else 0.0,
                "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            })
            if stop.signum is not None:
                info["signal"] = signal.Signals(stop.signum).name
            _write_json(run_dir / "run.json", info)
    result = RunResult(run_dir, status, n_steps, frames, t_now, wall, n, psps)
    log(f"{status}: t = {t_now:.6g} s in {n_steps} steps, {frames} frames, "
        f"{wall:.1f} s wall, {psps / 1e6:.2f} M particle-steps/s -> {run_dir}")
    if status == "interrupted":
        raise Interrupted(str(run_dir))
    if status.startswith("failed"):
        raise BlowUp(status[len("failed: "):])
    return result
