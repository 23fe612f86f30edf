"""The run loop: a case in, a run directory out.

`Simulation` owns the schedules (frames every output.every and probe samples every
output.probe_every of simulated time, both hit exactly) and the stop conditions (end time,
time.max_steps, Ctrl-C/SIGTERM, a non-finite state); everything that consumes the run is an
`Output` with the same few hooks (frame writers, bodies, diagnostics, probes, progress,
run.json, checkpoints). Every finished frame is on disk before the next step, so an
interrupted or crashed run keeps what it wrote; run.json says how it ended. `run_case` wires
a case to a Simulation with the standard outputs and RUN_DIR/run.log; `resume_run` carries a
run on from its last checkpoint (sphcli.checkpoint), its outputs first cut back to it.
"""
from __future__ import annotations

import datetime as _dt
import json
import logging
import math
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from sphcli import __version__, parallel
from sphcli import checkpoint as ckpt
from sphcli.case import Case, case_to_toml, load_case
from sphcli.diagnostics import diagnostics_columns, frame_diagnostics
from sphcli.geometry import write_block_surfaces
from sphcli.io import WRITERS, DiagnosticsCSV, output_note
from sphcli.io.atomic import output_error, remove_quietly, write_atomic
from sphcli.io.bodies import BodiesWriter
from sphcli.io.lock import RunLock, RunLocked  # noqa: F401 - RunLocked: run_case raises it
from sphcli.io.runfiles import CASE_HEADER, remove_sphcli_files, sphcli_files
from sphcli.model import Model, derive
from sphcli.probes import ProbeSampler
from sphcli.resources import check_resources
from sphcli.runlog import LOG_FILE, Progress, callback_logging, progress_every_default, run_logging
from sphcli.schemes import SCHEMES
from sphcli.solver import PHASES, BlowUp, Solver
from sphcli.state import block_rounding, format_block_rounding, initial_state

log = logging.getLogger(__name__)

# What sphcli writes at the top of a run directory, by name; inside vtu/, bodies/ and
# export/ the names its writers produce (sphcli.io.runfiles.FOLDERS). Only these are
# removed by --overwrite, never another file.
RUN_FILES = ("case.toml", "run.json", LOG_FILE, "diagnostics.csv", "particles.vtkhdf",
             "particles.pvd", "bodies.csv", "bodies.h5", "probes.csv", ".sphcli-reserve",
             "surface.vtkhdf", "surface.pvd", *ckpt.FILES)


class OutputExists(Exception):
    """The run directory holds results and --overwrite was not given, or it is not a
    directory, or the run would replace its own case file."""


class Interrupted(Exception):
    """Ctrl-C or SIGTERM stopped the run; the frames written so far are intact."""


def versions() -> dict[str, str]:
    return {"sphcli": __version__, "numba": numba.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def check_run_dir(run_dir: Path, case_file: str | Path | None = None) -> None:
    """Refuse, before anything is written, a run directory that is a file, or whose
    outputs would replace the case file being run (-o the case file's own folder)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise OutputExists(f"{run_dir}: exists and is not a directory")
    if case_file:
        case_file = Path(case_file).resolve()
        ours = {(run_dir / f).resolve() for f in RUN_FILES}
        if case_file in ours:
            raise OutputExists(
                f"{run_dir}: the run would write {case_file.name} over the case file being "
                f"run ({case_file}); choose another run directory with -o (e.g. -o "
                f"{run_dir / 'run'})")


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Refuse to touch earlier results unless asked; with overwrite remove only the files
    sphcli wrote (sphcli.io.runfiles), by name. Call it holding the run's lock."""
    check_run_dir(run_dir)
    if run_dir.exists():
        ours = sphcli_files(run_dir, RUN_FILES)
        if ours and not overwrite:
            raise OutputExists(f"{run_dir}: holds results of an earlier run "
                               f"(use --overwrite to replace them, or -o to choose another)")
        remove_sphcli_files(run_dir, ours)
    run_dir.mkdir(parents=True, exist_ok=True)


def _write_json(path: Path, data: dict, indent: int | None = 2) -> None:
    """Atomically (sphcli.io.atomic.write_atomic); an OutputWriteError naming path."""
    write_atomic(path, json.dumps(data, indent=indent, default=float) + "\n")


def io_error_text(e: BaseException) -> str:
    """"FILE: what went wrong" of an OSError (the file it names, if any)."""
    if isinstance(e, OSError) and e.strerror:
        return f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    return str(e)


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
    second signal during the stepping raises KeyboardInterrupt at once.

    A second signal during the setup (``setup`` True: numba may be compiling) ends the
    process at once with exit code 130, after ``hard_stop`` (which records the stop in
    run.json): an exception raised inside numba's compiler leaves it half-done (a
    RuntimeError traceback, exit 1), and while LLVM compiles, for seconds at a time, Python
    runs no signal handler at all. So a watcher thread reads the signals from the wakeup
    fd that Python's C-level handler writes at once, and acts on the second one itself.

    After the run ends (armed False) signals are ignored so that run.json is always
    written. Installed only in the main thread (Python allows signal handlers nowhere else).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, hard_stop: Callable[[int], None] | None = None):
        self.signum: int | None = None
        self.count = 0
        self.armed = True  # False once the run is winding down
        self.setup = True  # False once the stepping starts (everything is compiled)
        self.hard_stop = hard_stop
        self._old: dict[int, object] = {}
        self._wakeup: tuple[int, int] | None = None  # (read end, write end)
        self._old_wakeup = -1
        self._seen = 0  # signals the watcher read
        self._lock = threading.Lock()

    def _handle(self, signum, frame):
        self.count += 1
        if self.signum is None:
            self.signum = signum
        if self.armed and self.count > 1:
            if self.setup:
                self._exit_now(signum)
            raise KeyboardInterrupt

    def _exit_now(self, signum: int) -> None:
        """End the process at once (the second signal during setup), from either thread."""
        with self._lock:  # the first caller exits; a second one waits for that
            if self.hard_stop is not None:
                try:
                    self.hard_stop(signum)
                except Exception:  # noqa: BLE001 - exiting anyway: say so below
                    pass
            try:
                os.write(2, b"sphcli: interrupted during setup (a second signal): stopped "
                            b"at once\n")
            finally:
                os._exit(130)

    def _watch(self, fd: int) -> None:
        try:
            while data := os.read(fd, 64):
                for b in data:
                    if b in self.SIGNALS:
                        self._seen += 1
                        if self._seen > 1 and self.armed and self.setup:
                            self._exit_now(b)
        except OSError:
            pass
        finally:
            os.close(fd)

    def __bool__(self) -> bool:
        return self.signum is not None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
            try:
                r, w = os.pipe()
                os.set_blocking(w, False)
                self._old_wakeup = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
            except (OSError, ValueError):  # no pipes here: the Python handler alone
                return self
            self._wakeup = (r, w)
            threading.Thread(target=self._watch, args=(r,), name="sphcli-signals",
                             daemon=True).start()
        return self

    def __exit__(self, *exc):
        if self._wakeup is not None:
            signal.set_wakeup_fd(self._old_wakeup)
            os.close(self._wakeup[1])  # the watcher reads end-of-file and closes its end
            self._wakeup = None
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()


class Output:
    """One consumer of a Simulation. The hooks get the Simulation (sim.solver holds the
    state, sim.case / sim.model the settings); each does nothing unless overridden.

    on_start     the solver is built, before the first frame (open what needs the solver)
    on_frame     a frame time: the state is computed at exactly that time
    on_sample    a probe time (output.probe_every): the state is computed at that time
    on_stepping  setup (compiling, the first frame) is over: the timed stepping starts
    on_step      after each step
    on_end       once, however the run ended (sim.status says how): close files here
    on_abort     instead of on_end, when a second signal during setup ends the process at
                 once (from another thread, while numba compiles): record the stop, touch
                 nothing that the run may be writing
    """

    def on_start(self, sim: Simulation) -> None: ...
    def on_frame(self, sim: Simulation) -> None: ...
    def on_sample(self, sim: Simulation) -> None: ...
    def on_stepping(self, sim: Simulation) -> None: ...
    def on_step(self, sim: Simulation) -> None: ...
    def on_end(self, sim: Simulation) -> None: ...
    def on_abort(self, sim: Simulation) -> None: ...


class Simulation:
    """The run loop. run() steps the solver from t = 0 to time.end, stopping early at
    time.max_steps, on SIGINT/SIGTERM or a non-finite state, and calls the outputs' hooks:
    on_frame at 0, every output.every and at the end (or where the run stopped); on_sample,
    when sample_every is given, at 0 and every sample_every. The solver's step is shortened
    so that both schedules are hit exactly. run() returns the status that run.json records
    ("completed", "stopped at time.max_steps", "interrupted", "failed: ...") and raises
    only what is not a stop (a bug, an I/O error), after on_end."""

    # The SIGINT/SIGTERM flag (sphcli.mpi.run: one that all ranks agree on).
    stop_request = _StopRequest

    def __init__(self, case: Case, model: Model, init, *, threads: int,
                 outputs: Sequence[Output], sample_every: float | None = None,
                 resume: ckpt.Checkpoint | None = None):
        self.case = case
        self.model = model
        self.init = init
        self.threads = threads
        self.outputs = list(outputs)
        self.sample_every = sample_every
        self.t_end = case.time.end
        self.every = case.output.every
        self.max_steps = case.time.max_steps
        self.particles = init.pos.shape[1]
        self.solver: Solver | None = None
        self.status = "running"
        self.signum: int | None = None  # the signal that stopped the run
        self.frames = 0
        self.samples = 0
        self.checkpoints = 0  # checkpoints written, and the wall time they took
        self.checkpoint_s = 0.0
        self.last_frame_t = math.nan
        self.output_s = 0.0  # wall time in frame and sample hooks, after setup
        self.wall0 = time.perf_counter()
        self.setup_s = math.nan  # wall time to the end of the first step: compilation, loading
        self.steps0 = 0  # steps before the timed stepping (the first one)
        self._k_sample = 0  # the next sample is at _k_sample * sample_every
        self.k_out = 1  # the next frame is at k_out * every (or time.end)
        self.k_checkpoint = 1  # the next output.checkpoint_every checkpoint, likewise
        self.frame_times: list[float] = []
        # True between steps, where the state is complete (a checkpoint may be taken);
        # False from the start of a step to the end of its frame, sample and hooks.
        self.at_boundary = False
        self.resume = resume  # a checkpoint to start from instead of t = 0
        self._stats: dict | None = None
        self._stop: _StopRequest | None = None

    @property
    def t(self) -> float:
        return self.solver.t if self.solver is not None else 0.0

    @property
    def steps(self) -> int:
        return self.solver.steps if self.solver is not None else 0

    def _build_solver(self) -> Solver:
        """The case's scheme's solver (sphcli.schemes)."""
        return SCHEMES[self.case.solver.scheme].build(self.case, self.model, self.init,
                                                      self.threads)

    def _restore(self, ck: ckpt.Checkpoint) -> None:
        """The checkpoint into the solver and the counters (sphcli.mpi.run: its own)."""
        ckpt.restore(self, ck)

    def _frame(self, stop=None, checked: bool = False) -> None:
        """on_frame for every output (the state computed at a frame time). The state is
        checked first (sphcli.guards; checked: it was already): a frame never holds a
        blown-up state. stop: raise KeyboardInterrupt after the frame if a signal came (in
        the loop, the next step boundary stops instead, with the frame's sample and hooks
        done)."""
        if not checked:
            self.solver.check()
        t0 = time.perf_counter()
        for o in self.outputs:
            o.on_frame(self)
        self.frames += 1
        self.last_frame_t = self.solver.t
        self.frame_times.append(self.solver.t)
        dt_out = time.perf_counter() - t0
        self.output_s += dt_out
        log.debug("frame %d: t = %.9g s, step %d, dt = %.4g s (%.3f s to write)",
                  self.frames - 1, self.solver.t, self.solver.steps, self.solver.dt, dt_out)
        if stop:  # a signal came while writing: stop now that the frame is complete
            raise KeyboardInterrupt

    def _tolerance(self) -> float:
        """How close to a frame or sample time counts as on it. Two schedule times closer
        than this (a frame at 6 x 0.05 = 0.30000000000000004 s, a sample at 15 x 0.02 =
        0.3 s) are one time: both are served by one step, not the second by a step of
        dt ~ 1e-16 s."""
        period = self.every if self.sample_every is None else min(self.every,
                                                                  self.sample_every)
        return 1e-9 * max(period, self.solver.dt)

    def _sample(self) -> None:
        """on_sample if a sample time is reached (the solver snapped to it)."""
        if (self.sample_every is None
                or self._k_sample * self.sample_every - self.solver.t > self._tolerance()):
            return
        t0 = time.perf_counter()
        # compute() is what the next step would do first: it reuses it, so the probes
        # read the pressures of the positions they sample at no extra cost.
        self.solver.compute()
        for o in self.outputs:
            o.on_sample(self)
        self.samples += 1
        while self._k_sample * self.sample_every - self.solver.t <= self._tolerance():
            self._k_sample += 1
        self.output_s += time.perf_counter() - t0

    def _start_stepping(self) -> None:
        """Everything up to the end of the first step is setup: compiling or loading the
        kernels (the first force evaluation compiles the pair passes, the first step the
        integrator's and the bodies' functions), the first frame. Rates, the ETA and the
        per-step times are measured from here."""
        self.setup_s = time.perf_counter() - self.wall0
        if self._stop is not None:
            self._stop.setup = False  # compiled: a second signal may now raise
        self.output_s = 0.0
        self.steps0 = self.solver.steps
        self.solver.timers = dict.fromkeys(PHASES, 0.0)
        for o in self.outputs:
            o.on_stepping(self)

    def run(self) -> str:
        status = "completed"
        with self.stop_request(hard_stop=self._abort) as stop:
            self._stop = stop
            try:
                self.solver = solver = self._build_solver()
                if self.resume is not None:
                    self._restore(self.resume)
                    if self.t_end != self.resume.meta["t_end"]:  # --end-time: re-aim
                        self.k_out = ckpt.next_index(self.last_frame_t, self.every)
                for o in self.outputs:
                    o.on_start(self)
                if self.resume is None:
                    solver.compute()
                    self._frame(stop)
                    self._sample()
                every, t_end = self.every, self.t_end
                while solver.t < t_end * (1 - 1e-12):
                    self.at_boundary = True
                    if stop:
                        raise KeyboardInterrupt
                    if self.max_steps and solver.steps >= self.max_steps:
                        status = "stopped at time.max_steps"
                        break
                    frame_t = min(self.k_out * every, t_end)
                    target = frame_t
                    if self.sample_every is not None:
                        target = min(frame_t, self._k_sample * self.sample_every)
                    self.at_boundary = False
                    solver.step(dt_max=target - solver.t)
                    if not math.isfinite(self.setup_s):
                        self._start_stepping()
                    tol = self._tolerance()
                    if target - solver.t <= tol:
                        solver.t = target  # snap: output and probe times are hit exactly
                        if frame_t - target <= tol:  # the frame time, or one within tol
                            solver.compute()
                            self._frame()
                            self.k_out += 1
                    self._sample()
                    for o in self.outputs:
                        o.on_step(self)
                self.at_boundary = True
                if solver.t != self.last_frame_t:  # stopped between output times (max_steps)
                    self.at_boundary = False
                    solver.compute()
                    self._frame()
                    self.at_boundary = True
                    if stop:
                        raise KeyboardInterrupt
            except KeyboardInterrupt:
                status = "interrupted"
            except BlowUp as e:
                status = f"failed: {e}"
                self._last_good_frame()
            except OSError as e:  # an output could not be written (a full disk): no frame lost
                status = f"failed: I/O error: {io_error_text(e)}"
                raise
            except BaseException as e:  # a bug or an I/O error: record it, then let it through
                status = f"failed: {type(e).__name__}: {e}"
                raise
            finally:
                stop.armed = False
                self.status = status
                self.signum = stop.signum
                self._end()
        return status

    def _last_good_frame(self) -> None:
        """After a blow-up: the last state the guard copied (1 to SNAPSHOT_EVERY steps
        before the failure) as a final frame, unless it is the last frame already."""
        s = self.solver
        if s is None or not s.guard.restore(s):
            log.warning("no state passed the blow-up check: no frame is written")
            return
        if s.t == self.last_frame_t:
            return
        s.compute()
        self._frame(False, checked=True)
        log.warning(f"the last good state (step {s.steps}, t = {s.t:.6g} s) is the final "
                    f"frame")

    def _abort(self, signum: int) -> None:
        """on_abort for every output: the process ends at once (see _StopRequest)."""
        self.status = "interrupted"
        self.signum = signum
        for o in self.outputs:
            try:
                o.on_abort(self)
            except Exception:  # noqa: BLE001 - the others still get theirs
                pass

    def _end(self) -> None:
        """on_end for every output, each even if an earlier one raised (the first error
        is raised after all, unless the run failed already: then it is only logged, and the
        run's own error goes on). An I/O error on closing makes the status "failed: I/O
        error: ..." for the outputs after it (run.json is the last)."""
        failed = self.status.startswith("failed")
        first = None
        for o in self.outputs:
            try:
                o.on_end(self)
            except Exception as e:  # noqa: BLE001 - close the rest, then report it
                if failed:
                    log.warning(f"while closing the outputs: {io_error_text(e)}")
                    continue
                first = first or e
                if isinstance(e, OSError) and not self.status.startswith("failed"):
                    self.status = f"failed: I/O error: {io_error_text(e)}"
        if first is not None:
            raise first

    def stats(self) -> dict:
        """Wall time, throughput and time per step of the run; measured on the first call
        (at the end of the run), the same numbers afterwards."""
        if self._stats is None:
            wall = time.perf_counter() - self.wall0
            setup = self.setup_s
            stepping = wall - setup if math.isfinite(setup) else wall
            n_steps = self.steps - self.steps0  # the timed steps (after the first)
            per = 1e3 / max(n_steps, 1)
            timers = self.solver.timers if self.solver is not None else {}
            self._stats = {
                "wall_time_s": wall, "setup_time_s": setup if math.isfinite(setup) else None,
                "particle_steps_per_s": (self.particles * n_steps / stepping
                                         if stepping > 0 else 0.0),
                # Per step over the stepping (setup excluded); total = stepping wall time.
                "ms_per_step": {**{p: per * timers.get(p, 0.0) for p in PHASES},
                                "output": per * self.output_s, "total": per * stepping},
                "output_fraction": self.output_s / stepping if stepping > 0 else 0.0,
                "checkpoints": self.checkpoints, "checkpoint_time_s": self.checkpoint_s,
            }
        return self._stats


# --- the standard outputs ------------------------------------------------------------------

class FrameWriters(Output):
    """The particle frames in each of the case's output formats (sphcli.io.WRITERS)."""

    def __init__(self, writers):
        self.writers = list(writers)

    def on_frame(self, sim):
        points, fields = sim.solver.frame()
        for w in self.writers:
            w.write(sim.solver.t, sim.solver.steps, points, fields)

    def on_end(self, sim):
        for w in self.writers:
            w.close()


class BodiesOutput(Output):
    """bodies.csv / bodies.h5 / bodies/ of a case with [[bodies]], per frame."""

    def __init__(self, run_dir: Path, attrs: dict[str, str],
                 frame_times: list[float] | None = None):
        self.run_dir = run_dir
        self.attrs = attrs
        self.frame_times = frame_times  # a resumed run: append after these frames
        self.writer: BodiesWriter | None = None

    def on_start(self, sim):
        if sim.solver.bodies is not None and sim.case.bodies:
            self.writer = BodiesWriter(self.run_dir, sim.solver.bodies, sim.model.dim, self.attrs,
                                       frame_times=self.frame_times)

    def on_frame(self, sim):
        if self.writer is not None:
            self.writer.write(sim.solver.t, sim.solver.steps)

    def on_end(self, sim):
        if self.writer is not None:
            self.writer.close()


class DiagnosticsOutput(Output):
    """diagnostics.csv: a row of global quantities per frame (flushed)."""

    def __init__(self, run_dir: Path, dim: int, keep: int | None = None,
                 extra: tuple[str, ...] = ()):
        # extra: the scheme's own columns after WCSPH's (sphcli.schemes.Scheme.columns)
        self.csv = DiagnosticsCSV(run_dir / "diagnostics.csv",
                                  diagnostics_columns(dim) + list(extra), keep)

    def on_frame(self, sim):
        s, m = sim.solver, sim.model
        d = frame_diagnostics(s.pos, s.vel, s.rho, s.kind, m.mass, m.gravity, m.rho0)
        self.csv.write({"time": s.t, "step": s.steps, "dt": s.dt, **d,
                        "penetrations": s.penetrations + s.wall_penetrations(),
                        "wall_time": time.perf_counter() - sim.wall0,
                        **s.scheme_diagnostics()})

    def on_end(self, sim):
        self.csv.close()


class ProbesOutput(Output):
    """probes.csv: the case's [[probes]] at each sample time."""

    def __init__(self, run_dir: Path, keep: int | None = None):
        self.run_dir = run_dir
        self.keep = keep  # a resumed run: append after this many samples
        self.sampler: ProbeSampler | None = None

    def on_start(self, sim):
        self.sampler = ProbeSampler(sim.case, sim.model, self.run_dir, self.keep)

    def on_sample(self, sim):
        s = sim.solver
        self.sampler.sample(s.t, s.steps, s.pos, s.vel, s.rho, s.p, s.kind)

    def on_end(self, sim):
        if self.sampler is not None:
            self.sampler.close()


class ProgressOutput(Output):
    """The progress bar (a terminal) and the periodic progress lines (sphcli.runlog)."""

    def __init__(self, t_end: float, bar: bool, every: float):
        self.progress = Progress(t_end, bar, every)

    def on_stepping(self, sim):
        self.progress.restart(sim.t, sim.steps)

    def on_step(self, sim):
        self.progress.update(sim.t, sim.steps)

    def on_end(self, sim):
        if self.progress.bar:
            self.progress.update(sim.t, sim.steps, force=True)
        self.progress.close()


class CheckpointOutput(Output):
    """RUN_DIR/checkpoint.h5 (sphcli.checkpoint): at the first step boundary at or after
    each multiple of output.checkpoint_every (simulated time; a step is never shortened for
    it, so checkpoints change no result), every output.checkpoint_wall minutes of wall time,
    and at a clean stop (the end, time.max_steps, Ctrl-C/SIGTERM at a step boundary)."""

    CLEAN = ("completed", "stopped at time.max_steps", "interrupted")

    def __init__(self, run_dir: Path, every: float | None, wall_minutes: float):
        self.run_dir = run_dir
        self.every = every
        self.wall_s = 60.0 * wall_minutes if wall_minutes > 0 else None
        self.last = time.perf_counter()

    def on_start(self, sim):
        self.last = time.perf_counter()

    def due(self, sim) -> bool:
        return ((self.every is not None and sim.t >= sim.k_checkpoint * self.every)
                or (self.wall_s is not None and time.perf_counter() - self.last >= self.wall_s))

    def on_step(self, sim):
        if self.due(sim):
            self.save(sim)

    def on_end(self, sim):
        if sim.at_boundary and sim.status in self.CLEAN and sim.solver is not None:
            self.save(sim)

    def _write(self, sim) -> None:
        ckpt.write(self.run_dir, *ckpt.capture(sim))

    def save(self, sim) -> None:
        t0 = time.perf_counter()
        if self.every is not None:
            sim.k_checkpoint = ckpt.next_index(sim.t, self.every)
        self._write(sim)
        self.last = time.perf_counter()
        sim.checkpoints += 1
        sim.checkpoint_s += self.last - t0
        sim.output_s += self.last - t0
        log.debug("checkpoint: t = %.9g s, step %d (%.3f s to write)", sim.t, sim.steps,
                  self.last - t0)


class RunJSON(Output):
    """run.json: the provenance at the start (status "running"), how the run ended and its
    timings at the end (written last, atomically).

    So that the end can be recorded on a full disk, RESERVE_BYTES are set aside at the start
    (RUN_DIR/.sphcli-reserve) and freed just before the last write; if that write still
    fails, a compact run.json with the outcome alone is tried, and failing that stderr says
    that run.json is stale."""

    RESERVE = ".sphcli-reserve"  # RUN_FILES names it too
    RESERVE_BYTES = 256 << 10

    def __init__(self, path: Path, info: dict):
        self.path = path
        self.info = info
        self.reserve = path.parent / self.RESERVE
        try:
            with open(self.reserve, "wb") as f:
                os.posix_fallocate(f.fileno(), 0, self.RESERVE_BYTES)
        except OSError as e:
            remove_quietly(self.reserve)
            raise output_error(e, self.reserve, "no room to start the run") from e
        _write_json(path, info)

    def on_end(self, sim):
        remove_quietly(self.reserve)
        try:
            self._on_end(sim)
        except OSError as e:
            brief = {k: self.info.get(k) for k in ("case", "status", "steps", "frames",
                                                   "t_end", "started", "finished")}
            try:
                _write_json(self.path, brief, indent=None)
                log.warning(f"{self.path}: only the outcome is recorded ({io_error_text(e)})")
            except OSError as e2:
                sys.stderr.write(f"sphcli: error: {self.path}: the run's end is not recorded "
                                 f"({io_error_text(e2)}): it still says \"running\"; the "
                                 f"run ended: {sim.status}\n")
            if not sim.status.startswith("failed"):
                raise

    def _on_end(self, sim):
        finished = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        self.info.update({"status": sim.status, "steps": sim.steps, "frames": sim.frames,
                          "t_end": sim.t, **sim.stats(), "finished": finished})
        self.info.pop("signal", None)
        if sim.signum is not None:
            self.info["signal"] = signal.Signals(sim.signum).name
        if self.info.get("resumes"):  # this segment's end, in its own record too
            self.info["resumes"][-1].update({"status": sim.status, "t_end": sim.t,
                                             "steps": sim.steps, "finished": finished,
                                             "wall_time_s": sim.stats()["wall_time_s"]})
        _write_json(self.path, self.info)

    def on_abort(self, sim):
        """The counters as they stand (no timings: the run stopped during setup)."""
        self.info.update({"status": sim.status, "steps": sim.steps, "frames": sim.frames,
                          "t_end": sim.t, "signal": signal.Signals(sim.signum).name,
                          "finished": _dt.datetime.now(_dt.UTC)
                          .isoformat(timespec="seconds")})
        _write_json(self.path, self.info)


def run_case(case: Case, run_dir: Path, *, threads: int, overwrite: bool = False,
             progress: bool = False, log: Callable[[str], None] | None = None,
             source: str = "", progress_every: float | None = None,
             log_level: int = logging.INFO, force: bool = False,
             threading_layer: str | None = None) -> RunResult:
    """Run a validated case into run_dir. Raises OutputExists before writing anything
    (RunLocked if another live process writes run_dir),
    Interrupted after a clean stop (SIGINT/SIGTERM; run.json says "interrupted"), BlowUp if
    the state left the model's bounds (sphcli.guards; run.json says "failed: ...").

    progress: draw the terminal bar on stderr. progress_every: seconds of wall time between
    progress lines (default SPHCLI_PROGRESS_EVERY or 30 s). log: also hand each message
    (INFO and above) to this function. log_level: what RUN_DIR/run.log records (INFO, or
    DEBUG for per-frame lines). threading_layer: numba's thread pool (sphcli.parallel;
    default $SPHCLI_THREADING_LAYER or sphcli.parallel.DEFAULT), applied unless the pool
    runs already. Logging handlers are added for the run only.
    Raises ResourceError (before writing anything) if the run needs more memory than is
    available, or would write more than the free disk (unless force).

    Under an MPI launcher with several ranks (mpiexec -n N) the run is split over them
    (sphcli.mpi.run, docs/mpi.md); otherwise mpi4py is not even imported."""
    from sphcli.mpi import under_mpi

    if under_mpi():
        from sphcli.mpi.run import run_case_mpi

        return run_case_mpi(case, run_dir, threads=threads, overwrite=overwrite,
                            progress=progress, log=log, source=source,
                            progress_every=progress_every, log_level=log_level, force=force,
                            threading_layer=threading_layer)
    return run_case_here(case, run_dir, threads=threads, overwrite=overwrite,
                         progress=progress, log=log, source=source,
                         progress_every=progress_every, log_level=log_level, force=force,
                         threading_layer=threading_layer)


def run_case_here(case: Case, run_dir: Path, *, threads: int, overwrite: bool = False,
                  progress: bool = False, log: Callable[[str], None] | None = None,
                  source: str = "", progress_every: float | None = None,
                  log_level: int = logging.INFO, force: bool = False,
                  threading_layer: str | None = None, simulation: type | None = None,
                  info: dict | None = None) -> RunResult:
    """run_case in this process. simulation: the Simulation class (sphcli.mpi.run gives its
    own on rank 0); info: more entries for run.json."""
    parallel.configure(threading_layer)  # ThreadingError (a ValueError): before any output
    parallel.start_pool()
    model: Model = derive(case)  # may raise ValueError: before any output is touched
    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads = {threads}: allowed 1 to {numba.config.NUMBA_NUM_THREADS} "
                         f"on this machine")
    if progress_every is None:
        progress_every = progress_every_default()
    run_dir = Path(run_dir)
    check_run_dir(run_dir, source or None)
    notes: list[str] = []  # a large output: said once the run's log is open
    check_resources(case, model, run_dir, force=force, warn=notes.append)
    # The lock first: a live run's directory is neither cleaned nor written (RunLocked).
    with RunLock(run_dir):
        prepare_run_dir(run_dir, overwrite)
        with run_logging(run_dir, log_level), callback_logging(log):
            for note in notes:
                logging.getLogger(__name__).warning(note)
            return _run(case, model, run_dir, threads=threads, bar=progress,
                        progress_every=progress_every, source=source,
                        simulation=simulation or Simulation, extra=info or {})


def _run(case: Case, model: Model, run_dir: Path, *, threads: int, bar: bool,
         progress_every: float, source: str, simulation: type | None = None,
         extra: dict | None = None) -> RunResult:
    (run_dir / "case.toml").write_text(CASE_HEADER + case_to_toml(case))
    init = initial_state(case, model.bodies, model.hydrostatics)
    write_block_surfaces(run_dir, case)  # geometry/block_N.vtu, for ParaView
    n = init.pos.shape[1]
    info = {
        "case": case.meta.name, "case_file": source, "description": case.meta.description,
        "versions": versions(), "threads": threads, **parallel.in_use(), "particles": n,
        "dimension": model.dim, "dx": model.dx, "H": model.H, "c0": model.c0,
        "mass": model.mass, "output_every": case.output.every,
        "output_formats": list(case.output.formats), "command": sys.argv,
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "pid": os.getpid(), "host": platform.node(),
        "status": "running", **(extra or {}),
    }
    log.info(f"sphcli {__version__}: {case.meta.name}: {n} particles ({model.dim}D), "
             f"dx = {model.dx:g} m, H = {model.H:g} m, c0 = {model.c0:.4g} m/s, "
             f"threads = {threads}")
    log.info(output_note(case.output.formats, run_dir))
    for name, count in init.removed.items():
        log.info(f"body {name}: {count} fluid particles in or within dx/2 of its solid were "
                 f"left out")
    rounded = block_rounding(case)
    if rounded:  # one line: blocks are filled with whole spacings dx
        log.warning("blocks filled with a whole number of spacings dx, not the extent asked "
                    "for: " + "; ".join(format_block_rounding(k, r) for k, r in rounded.items()))
    for key, count in init.merged.items():
        log.warning(f"{key}: overlaps earlier blocks: {count} of its lattice sites lie in "
                    f"them and were left out (each point is filled once, by the first block)")
    return _simulate(case, model, run_dir, init, info, threads=threads, bar=bar,
                     progress_every=progress_every, simulation=simulation or Simulation)


def _outputs(case: Case, model: Model, run_dir: Path, threads: int,
             resume: ckpt.Checkpoint | None) -> list[Output]:
    """The standard outputs, new or (resume) reopened after the checkpoint's frames and
    samples, every later row, frame and file cut away. The call order of the hooks is this
    list's: within a frame the particles, then the bodies, then the diagnostics row; the
    checkpoint after everything of a step is written."""
    attrs = {"case": case.meta.name, "sphcli_version": __version__, "threads": str(threads),
             "numba_version": numba.__version__}
    o = case.output
    if resume is None:
        writers = [WRITERS[f](run_dir, model.dim, attrs, compression=o.compression)
                   for f in o.formats]
        frame_times = samples = frames = None
    else:
        m = resume.meta
        frames, samples, frame_times = m["frames"], m["samples"], m["frame_times"]
        # Each writer's resume takes what it needs to find its frames again.
        cut = {"vtkhdf": dict(frames=frames), "vtu": dict(frame_times=frame_times)}
        writers = [WRITERS[f].resume(run_dir, model.dim, attrs, compression=o.compression,
                                     **cut[f]) for f in o.formats]
    outputs: list[Output] = [FrameWriters(writers), BodiesOutput(run_dir, attrs, frame_times),
                             DiagnosticsOutput(run_dir, model.dim, frames,
                                               SCHEMES[case.solver.scheme].columns)]
    if o.surface:  # output.surface: a mesh per frame (sphcli.surface), after the particles'
        from sphcli.surface.output import SurfaceOutput

        outputs.append(SurfaceOutput(run_dir, model, attrs, threads, frames))
    if case.probes:
        outputs.append(ProbesOutput(run_dir, samples))
    outputs.append(CheckpointOutput(run_dir, o.checkpoint_every, o.checkpoint_wall))
    return outputs


def _simulate(case: Case, model: Model, run_dir: Path, init, info: dict, *,
              threads: int, bar: bool, progress_every: float,
              resume: ckpt.Checkpoint | None = None,
              simulation: type | None = None) -> RunResult:
    """Open the outputs (resume: cut back to the checkpoint), then run.json (status
    "running"), and run."""
    outputs = _outputs(case, model, run_dir, threads, resume)
    # run.json last, once everything else is closed.
    outputs += [ProgressOutput(case.time.end, bar, progress_every),
                RunJSON(run_dir / "run.json", info)]
    n = init.pos.shape[1]
    sample_every = (case.output.probe_every or case.output.every) if case.probes else None
    log.debug("run directory %s; frames every %g s, probe samples every %s s; outputs: %s",
              run_dir, case.output.every, sample_every,
              ", ".join(type(o).__name__ for o in outputs))
    sim = (simulation or Simulation)(case, model, init, threads=threads, outputs=outputs,
                                     sample_every=sample_every, resume=resume)
    status = sim.run()
    s = sim.stats()
    wall, psps = s["wall_time_s"], s["particle_steps_per_s"]
    result = RunResult(run_dir, status, sim.steps, sim.frames, sim.t, wall, n, psps)
    # A run that did not reach time.end is worth a warning (it shows with -q, too).
    # A failure's message is the error line that follows: not repeated here.
    shown = "failed" if status.startswith("failed") else status
    log.log(logging.INFO if status == "completed" else logging.WARNING,
            f"{shown}: t = {sim.t:.6g} s in {sim.steps} steps, {sim.frames} frames, "
            f"{wall:.1f} s wall, {psps / 1e6:.2f} M particle-steps/s -> {run_dir}")
    if status == "interrupted":
        raise Interrupted(str(run_dir))
    if status.startswith("failed"):
        raise BlowUp(status[len("failed: "):])
    return result


class ResumeError(Exception):
    """The run directory cannot be resumed (the message says why and what to do)."""


def resume_run(run_dir: Path, *, end_time: float | None = None, threads: int | None = None,
               progress: bool = False, log: Callable[[str], None] | None = None,
               progress_every: float | None = None, log_level: int = logging.INFO,
               threading_layer: str | None = None, simulation: type | None = None,
               info: dict | None = None) -> RunResult:
    """Carry a run on from its last checkpoint (sphcli.checkpoint): a killed, interrupted or
    failed run, or (end_time later than its end) a finished one. The case is the run's own
    RUN_DIR/case.toml; only time.end may change (end_time). Every output is first cut back
    to the checkpoint (frames, rows, samples and surface files after it go), then appended
    to; run.json gets a "resumes" record; run.log is appended to. threads defaults to the
    checkpoint's (bit-identical results need the same). Raises ResumeError or
    CheckpointError before touching anything (RunLocked if a live process still writes
    run_dir), then as run_case."""
    run_dir = Path(run_dir)
    from sphcli.mpi import under_mpi

    if under_mpi() and simulation is None:  # over the MPI ranks (sphcli.mpi.run)
        from sphcli.mpi.run import resume_run_mpi

        return resume_run_mpi(run_dir, end_time=end_time, threads=threads,
                              progress=progress, log=log, progress_every=progress_every,
                              log_level=log_level, threading_layer=threading_layer)
    if not run_dir.is_dir():
        raise ResumeError(f"{run_dir}: no such run directory")
    if not (run_dir / "case.toml").is_file():
        raise ResumeError(f"{run_dir}: no case.toml: not a run directory")
    parallel.configure(threading_layer)  # ThreadingError (a ValueError): before any output
    parallel.start_pool()
    with RunLock(run_dir):  # a run still going holds it (RunLocked)
        return _resume_locked(run_dir, end_time=end_time, threads=threads, progress=progress,
                              log=log, progress_every=progress_every, log_level=log_level,
                              simulation=simulation, extra=info or {})


def _resume_locked(run_dir: Path, *, end_time, threads, progress, log, progress_every,
                   log_level, simulation=None, extra=None) -> RunResult:
    case_file = run_dir / "case.toml"
    ck = ckpt.load(run_dir)
    overrides = (f"time.end={end_time!r}",) if end_time is not None else ()
    case = load_case(case_file, overrides)
    ckpt.check_case(ck, case)
    t_end = case.time.end
    if t_end < ck.t:
        raise ResumeError(f"{run_dir}: --end-time {t_end:g} s is before the checkpoint's "
                          f"t = {ck.t:.6g} s")
    if ck.t >= t_end * (1 - 1e-12):
        raise ResumeError(f"{run_dir}: the run is finished (t = {ck.t:.6g} s = time.end): "
                          f"give --end-time T with T > {ck.t:.6g} to extend it")
    if ck.meta["status"] == "stopped at time.max_steps" and case.time.max_steps \
            and ck.steps >= case.time.max_steps:
        raise ResumeError(f"{run_dir}: the run stopped at time.max_steps = "
                          f"{case.time.max_steps}: nothing to resume")
    model: Model = derive(case)
    threads = int(threads or ck.meta["threads"])
    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads = {threads}: allowed 1 to {numba.config.NUMBA_NUM_THREADS} "
                         f"on this machine")
    init = initial_state(case, model.bodies, model.hydrostatics)
    if init.pos.shape[1] != ck.meta["particles"]:
        raise ckpt.CheckpointError(f"{ck.path}: {ck.meta['particles']} particles, the case "
                                   f"{init.pos.shape[1]}")
    if progress_every is None:
        progress_every = progress_every_default()
    try:
        info = json.loads((run_dir / "run.json").read_text())
        if not isinstance(info, dict):
            raise ValueError("not an object")
    except (OSError, ValueError):
        info = {"case": case.meta.name, "versions": versions(), "particles": init.pos.shape[1],
                "dimension": model.dim}
    info.setdefault("resumes", []).append({
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "checkpoint": ck.path.name, "from_t": ck.t, "from_step": ck.steps,
        "from_status": info.get("status"), "threads": threads, "end_time": t_end,
        "command": sys.argv, "versions": versions(), **(extra or {})})
    info.update({"status": "running", "pid": os.getpid(), "host": platform.node(),
                 "threads": threads})
    with run_logging(run_dir, log_level, append=True), callback_logging(log):
        if end_time is not None:
            (run_dir / "case.toml").write_text(CASE_HEADER + case_to_toml(case))
        logging.getLogger(__name__).info(
            f"sphcli {__version__}: resuming {case.meta.name} from {ck.path.name}: "
            f"t = {ck.t:.6g} s, step {ck.steps}, {ck.meta['frames']} frames; to t = "
            f"{t_end:g} s, threads = {threads}")
        written_by = ck.meta.get("sphcli_version")
        if written_by != __version__:
            # The state reads back (the format is checked), but the code that goes on from
            # it is another: the rest of the run need not match what the first would give.
            logging.getLogger(__name__).warning(
                f"{ck.path}: written by sphcli {written_by}, resumed by sphcli "
                f"{__version__}: the resumed part is not guaranteed to be bit-identical to "
                f"an uninterrupted run of either version")
        return _simulate(case, model, run_dir, init, info, threads=threads, bar=progress,
                         progress_every=progress_every, resume=ck, simulation=simulation)
