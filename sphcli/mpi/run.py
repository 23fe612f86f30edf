"""``mpiexec -n N sphcli run case.toml``: one case on N ranks (docs/mpi.md).

Rank 0 does what a one-process run does (the lock, the run directory, run.log, the
writers, the progress, run.json, checkpoints) with a DistributedSolver (sphcli.mpi.solver)
in place of the Solver: its compute() gathers each frame and probe sample on rank 0 in the
one-process order, so the files are the one-process run's. The other ranks build the same
case and model, wait for rank 0 to have opened the run directory, then run the same loop
with no outputs but their part of the checkpoints and no logging: they write nothing.
``mpiexec -n N sphcli run --resume RUN_DIR`` resumes any checkpoint likewise
(resume_run_mpi).

What is not built is refused before anything is written, on every rank, naming the key
and what is allowed (MPIRefused: the CLI's exit 2 and one message, from rank 0).
"""
from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sphcli.case.tomltext import toml_repr


class MPIRefused(ValueError):
    """A case key or a command that a run over several MPI ranks does not support."""


@dataclass(frozen=True)
class Refusal:
    """A case key an MPI run refuses: bad(case, model) -> the offending value or None."""

    key: str
    bad: Callable
    why: str
    allowed: str


def _all_periodic(case, model):
    per = model.grid.periodic[:model.dim]
    return list(case.domain.periodic) if per.all() else None


REFUSALS: tuple[Refusal, ...] = (
    Refusal("solver.scheme", lambda c, m: c.solver.scheme if c.solver.scheme != "wcsph"
            else None, "DFSPH over MPI ranks is not built", "\"wcsph\""),
    Refusal("bodies", lambda c, m: f"{len(c.bodies)} [[bodies]]" if c.bodies else None,
            "bodies across ranks (loads reduced, free bodies integrated on every rank) are "
            "not built", "no [[bodies]]"),
    Refusal("time.integrator", lambda c, m: c.time.integrator
            if c.time.integrator != "symplectic_euler" else None,
            "velocity Verlet carries the end-of-step accelerations into the next step, "
            "which the ghost exchange does not", "\"symplectic_euler\""),
    Refusal("surface_tension.enabled", lambda c, m: True if c.surface_tension.enabled
            else None, "surface tension removes its net force, a sum over every particle, "
            "inside the pass: over ranks that sum is not built", "false"),
    Refusal("output.surface", lambda c, m: c.output.surface or None,
            "the free-surface mesh of an MPI run is not built (run `sphcli surface RUN_DIR` "
            "afterwards)", "false"),
    Refusal("domain.periodic", _all_periodic,
            "every axis is periodic: the slabs need a non-periodic axis to cut across "
            "(a periodic cut axis is not built)", "at least one non-periodic axis"),
)


def refuse(case, model, ranks: int) -> None:
    """Raise MPIRefused for the first key an MPI run of `ranks` ranks cannot run."""
    for r in REFUSALS:
        v = r.bad(case, model)
        if v is not None:
            shown = v if isinstance(v, str) and v.endswith("]]") else toml_repr(v)
            raise MPIRefused(f"{r.key}: {shown} with {ranks} MPI ranks: {r.why} (allowed: "
                             f"{r.allowed}; or run it in one process, without mpiexec)")


def refuse_count(particles: int, ranks: int) -> None:
    """Raise MPIRefused for fewer particles than ranks (a rank would own none)."""
    if particles < ranks:
        raise MPIRefused(f"{particles} particles over {ranks} MPI ranks: fewer than one a "
                         f"rank (allowed: at most {particles} ranks, or a smaller "
                         f"particles.dx)")


def _quiet_unless_root(rank: int, code: int) -> None:
    """Ranks other than 0 leave at once with code (rank 0 says why)."""
    if rank != 0:
        raise SystemExit(code)


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _announcing(simulation, started: list):
    """simulation, setting started[0] once it builds its solver (rank 0: the others were
    told to start; a failure before then only tells them to stop)."""

    class Announcing(simulation):
        def _build_solver(self):
            started[0] = True
            return super()._build_solver()

    return Announcing


def _simulation_class(comm):
    """The Simulation over a DistributedSolver; a collective stop flag; checkpoints
    gathered on rank 0 (CollectiveCheckpoint)."""
    import copy

    from sphcli import checkpoint as ckpt
    from sphcli.mpi.solver import DistributedSolver
    from sphcli.simulation import CheckpointOutput, Simulation, _StopRequest

    class CollectiveCheckpoint(CheckpointOutput):
        """CheckpointOutput over the ranks: rank 0 decides when (its wall clock; the
        decision is broadcast every step), every rank sends its particles, rank 0 writes
        the one-process run's checkpoint (DistributedSolver.checkpoint_view). run_dir is
        None on the ranks other than 0."""

        def on_step(self, sim):
            if comm.bcast(self.due(sim), root=0):
                self.save(sim)

        def _write(self, sim) -> None:
            view = sim.solver.checkpoint_view()
            if view is not None:
                shim = copy.copy(sim)
                shim.solver = view
                ckpt.write(self.run_dir, *ckpt.capture(shim))

    class CollectiveStop(_StopRequest):
        """The stop flag as every rank sees it: set if a signal reached any rank (each
        evaluation is one allreduce; the run loop evaluates it at the same points on every
        rank)."""

        def __bool__(self) -> bool:
            return bool(comm.allreduce(int(self.signum is not None)))

    class MPISimulation(Simulation):
        stop_request = CollectiveStop

        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            o = self.case.output
            if comm.Get_rank() == 0:
                self.outputs = [CollectiveCheckpoint(c.run_dir, o.checkpoint_every,
                                                     o.checkpoint_wall)
                                if isinstance(c, CheckpointOutput) else c
                                for c in self.outputs]
            else:
                self.outputs = [CollectiveCheckpoint(None, o.checkpoint_every,
                                                     o.checkpoint_wall)]

        def _build_solver(self):
            if comm.Get_rank() == 0:
                # The run directory is ready: the others start (a resume: with the case
                # and the checkpoint rank 0 read).
                comm.bcast(True if self.resume is None
                           else (self.case, self.resume, self.threads), root=0)
            return DistributedSolver(self.case, self.model, self.init, threads=self.threads,
                                     comm=comm, resume=self.resume)

        def _restore(self, ck) -> None:
            """The counters (ckpt.restore's); the state went into the DistributedSolver
            (any rank count: the checkpoint holds the one-process slot order)."""
            m = ck.meta
            self.frames, self.samples = int(m["frames"]), int(m["samples"])
            self.k_out, self._k_sample = int(m["k_out"]), int(m["k_sample"])
            self.k_checkpoint = int(m["k_checkpoint"])
            self.last_frame_t = float(m["last_frame_t"])
            self.frame_times = [float(x) for x in m["frame_times"]]

        def _end(self) -> None:
            # The record is collective: taken on every rank before rank 0's outputs close,
            # unless this rank alone failed (an I/O error, a bug: the others are elsewhere;
            # the job is then aborted, see run_case_mpi).
            alone = (self.status.startswith("failed")
                     and not self.status.startswith("failed: blow-up"))
            s = self.solver
            self.decomposition = None
            if isinstance(s, DistributedSolver):
                self.decomposition = (s.decomposition() if not alone else
                                      {"ranks": s.size, **s.stats, "cuts": s.cuts.tolist()})
            super()._end()

        def stats(self) -> dict:
            first = self._stats is None
            s = super().stats()
            if first and getattr(self, "decomposition", None) is not None:
                s["decomposition"] = self.decomposition
            return s

    return MPISimulation


def run_case_mpi(case, run_dir: Path, *, threads: int, overwrite: bool = False,
                 progress: bool = False, log=None, source: str = "",
                 progress_every: float | None = None, log_level: int = logging.INFO,
                 force: bool = False, threading_layer: str | None = None):
    """run_case over the MPI ranks (see the module docstring). Rank 0 returns the
    RunResult and raises what run_case raises; the other ranks return None and, where
    rank 0 fails, leave with SystemExit (its code) without a message of their own."""
    from sphcli.model import derive

    comm = _comm()
    rank, size = comm.Get_rank(), comm.Get_size()
    try:
        from sphcli.resources import count_particles

        model = derive(case)
        refuse(case, model, size)
        refuse_count(count_particles(case, model).low, size)
    except ValueError:
        _quiet_unless_root(rank, 2)
        raise
    simulation = _simulation_class(comm)
    if rank == 0:
        started = [False]
        Announcing = _announcing(simulation, started)

        from sphcli.simulation import Interrupted, run_case_here
        from sphcli.solver import BlowUp

        try:
            return run_case_here(case, Path(run_dir), threads=threads, overwrite=overwrite,
                                 progress=progress, log=log, source=source,
                                 progress_every=progress_every, log_level=log_level,
                                 force=force, threading_layer=threading_layer,
                                 simulation=Announcing,
                                 info={"mpi_ranks": size, "mpi": _mpi_version()})
        except BaseException as e:
            if not started[0]:
                comm.bcast(False, root=0)  # the others stop: nothing was started
            elif not isinstance(e, (BlowUp, Interrupted)):
                # Not a stop every rank agreed on (an I/O error of a writer, a bug): the
                # others wait in a collective; say it as the CLI would and end the job.
                from sphcli.simulation import io_error_text

                text = (io_error_text(e) if isinstance(e, OSError)
                        else f"{type(e).__name__}: {e}")
                sys.stderr.write(f"sphcli: error: {text} (rank 0; the MPI job is "
                                 f"aborted)\n")
                _abort_all(comm, traceback=not isinstance(e, OSError))
            raise
    if not comm.bcast(None, root=0):
        raise SystemExit(2)  # rank 0 failed before the run (it says why)
    return _run_other(case, model, comm, simulation, threads=threads,
                      threading_layer=threading_layer)


def resume_run_mpi(run_dir: Path, *, end_time=None, threads=None, progress=False, log=None,
                   progress_every=None, log_level=logging.INFO, threading_layer=None):
    """resume_run over the MPI ranks, from any checkpoint (one written by a run on any
    number of ranks: it holds the one-process slot order). Rank 0 does the resume's checks
    and cuts the outputs back; the others get the case and the checkpoint from it."""
    from sphcli.model import derive

    comm = _comm()
    rank, size = comm.Get_rank(), comm.Get_size()
    simulation = _simulation_class(comm)
    if rank != 0:
        payload = comm.bcast(None, root=0)
        if not payload:
            raise SystemExit(2)  # rank 0 failed before the run (it says why)
        case, ck, threads = payload
        return _run_other(case, derive(case), comm, simulation, threads=threads,
                          threading_layer=threading_layer, resume=ck)
    from sphcli.case import load_case
    from sphcli.simulation import Interrupted, resume_run
    from sphcli.solver import BlowUp

    started = [False]
    Announcing = _announcing(simulation, started)

    try:
        case_file = Path(run_dir) / "case.toml"
        if case_file.is_file():  # else resume_run says what is wrong
            overrides = (f"time.end={end_time!r}",) if end_time is not None else ()
            case = load_case(case_file, overrides)
            from sphcli.resources import count_particles

            model = derive(case)
            refuse(case, model, size)
            refuse_count(count_particles(case, model).low, size)
        return resume_run(run_dir, end_time=end_time, threads=threads, progress=progress,
                          log=log, progress_every=progress_every, log_level=log_level,
                          threading_layer=threading_layer, simulation=Announcing,
                          info={"mpi_ranks": size})
    except BaseException as e:
        if not started[0]:
            comm.bcast(False, root=0)
        elif not isinstance(e, (BlowUp, Interrupted)):
            from sphcli.simulation import io_error_text

            text = (io_error_text(e) if isinstance(e, OSError)
                    else f"{type(e).__name__}: {e}")
            sys.stderr.write(f"sphcli: error: {text} (rank 0; the MPI job is aborted)\n")
            _abort_all(comm, traceback=not isinstance(e, OSError))
        raise


def _run_other(case, model, comm, simulation, *, threads, threading_layer, resume=None):
    """A rank other than 0 (rank 0 said go): the same loop, no output, no logging."""
    from sphcli import parallel
    from sphcli.state import initial_state

    logging.disable(logging.CRITICAL)
    parallel.configure(threading_layer)
    parallel.start_pool()
    init = initial_state(case, model.bodies, model.hydrostatics)
    sample_every = (case.output.probe_every or case.output.every) if case.probes else None
    sim = simulation(case, model, init, threads=threads, outputs=[],
                     sample_every=sample_every, resume=resume)
    try:
        status = sim.run()
    except BaseException:
        _abort_all(comm)
        raise
    if status == "interrupted":
        raise SystemExit(130)
    if status.startswith("failed"):
        raise SystemExit(1)
    return None


def _abort_all(comm, traceback: bool = True) -> None:
    """An error on one rank alone: the others may wait in a collective forever; end the
    job (with traceback: the traceback on this rank's stderr first)."""
    if traceback:
        import traceback as tb

        tb.print_exc()
    sys.stderr.flush()
    try:
        comm.Abort(1)
    finally:
        os._exit(1)  # MPI_Abort may return before the launcher's kill: say nothing more


def _mpi_version() -> str:
    from mpi4py import MPI

    return MPI.Get_library_version().strip().splitlines()[0]


__all__ = ["MPIRefused", "REFUSALS", "refuse", "refuse_count", "resume_run_mpi",
           "run_case_mpi"]
