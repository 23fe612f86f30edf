"""The command line: thin wrappers that parse arguments, call one library function and map
typed errors to exit codes (documented in docs/cli.md):

  0 success; 1 the simulation failed (non-finite state) or an output could not be written
  (a full disk); 2 bad input (case file, option, existing output, a run directory another
  live run is writing); 130 interrupted (Ctrl-C / SIGTERM; the frames written so far are intact).
"""
from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

import click

from sphcli import __version__

EXIT_FAILED = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130

# The names of sphcli.sweep.executors.EXECUTORS (tests/test_cli_usage.py checks they agree):
# importing that registry here would load numpy and the sweep on every start of the CLI,
# shell completion included.
EXECUTORS = ("local", "dask")


def _fail(message: str, code: int = EXIT_INPUT):
    click.echo(f"sphcli: error: {message}", err=True)
    sys.exit(code)


def _load(case_file: str, overrides: tuple[str, ...]):
    from sphcli.case import CaseError, load_case

    try:
        return load_case(case_file, overrides)
    except CaseError as e:
        _fail(str(e))


def _json_safe(obj):
    """inf / nan (an absent dt limit, say) as null: strict JSON has no Infinity; numpy
    scalars and arrays as plain numbers and lists."""
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy scalar/array
        obj = obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def _dumps(obj, **kw) -> str:
    return json.dumps(_json_safe(obj), allow_nan=False, default=str, **kw)


DEFAULT_BENCH_CASE = "dam_break_3d"  # an example shipped in the package (sphcli cases list)


def _default_bench_case() -> str:
    """The packaged example case, wherever sphcli is installed (never the working directory's
    cases/, which may hold anything)."""
    from sphcli.case.catalog import CatalogError, find
    from sphcli.data import MissingDataError

    try:
        return str(find(DEFAULT_BENCH_CASE).path)
    except (CatalogError, MissingDataError) as e:
        _fail(f"no CASE given and the default case is missing: {e}")


def _threading_layer_option(f):
    """--threading-layer (also env SPHCLI_THREADING_LAYER): numba's thread pool, chosen
    before any parallel kernel runs (sphcli.parallel)."""
    from sphcli.parallel import DEFAULT, ENV_LAYER, FALLBACK, layer_names

    return click.option(
        "--threading-layer", type=click.Choice(layer_names()), envvar=ENV_LAYER,
        show_envvar=True,
        help=f"numba's thread pool: omp (OpenMP; OMP_WAIT_POLICY=passive, GOMP_SPINCOUNT=1000 "
             f"unless either is set), "
             f"workqueue (numba's own), tbb (needs the tbb package) or default (numba's "
             f"choice). Default: {DEFAULT} ({FALLBACK} where OpenMP cannot load). See "
             f"docs/performance.md.")(f)


def _start_threads(layer: str | None) -> None:
    """Select the threading layer and start numba's pool, before anything runs; a layer
    that cannot be loaded is one error line (exit 2)."""
    from sphcli.parallel import ThreadingError, configure, start_pool

    try:
        configure(layer)
        start_pool()
    except ThreadingError as e:
        _fail(f"--threading-layer: {e}")


def _default_threads() -> int:
    import numba

    return numba.config.NUMBA_NUM_THREADS


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sphcli")
@click.pass_context
def cli(ctx):
    """sphcli: weakly compressible SPH simulations of liquids from TOML case files."""
    from sphcli.mpi import ranks_from_env

    ranks, rank = ranks_from_env()
    if ranks > 1 and ctx.invoked_subcommand != "run":
        # Under mpiexec -n N every rank would run the command: N sweeps, N exports
        # writing the same files. Only `run` is split over the ranks (docs/mpi.md).
        if rank != 0:
            sys.exit(EXIT_INPUT)
        _fail(f"{ctx.invoked_subcommand}: under mpiexec with {ranks} MPI ranks (allowed: "
              f"run; start `sphcli {ctx.invoked_subcommand}` without mpiexec)")


@cli.command()
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out", type=click.Path(file_okay=False),
              help="Run directory (default: runs/<case file stem>/).")
@click.option("--resume", "resume", type=click.Path(file_okay=False), metavar="RUN_DIR",
              help="Continue the run in RUN_DIR from its last checkpoint (a killed, "
                   "interrupted or failed run; with --end-time a finished one), with the "
                   "case it recorded; no CASE_FILE.")
@click.option("--end-time", type=float, help="Override time.end (s).")
@click.option("--threads", type=click.IntRange(min=1), help="Worker threads (default: all cores).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one dotted case key, VALUE as TOML (repeatable), "
                   "e.g. --set time.end=0.5.")
@click.option("--overwrite", is_flag=True, help="Replace the results in an existing run directory.")
@click.option("--force", is_flag=True,
              help="Run even if the estimated output is larger than the free disk.")
@click.option("-q", "--quiet", is_flag=True,
              help="Only warnings and errors on stderr, no progress (run.log is written "
                   "as without -q).")
@click.option("-v", "--verbose", is_flag=True,
              help="Debug messages too (e.g. a line per frame), on stderr and in run.log.")
@click.option("--progress-every", type=click.FloatRange(min=0, min_open=True),
              envvar="SPHCLI_PROGRESS_EVERY", default=30.0, show_default=True,
              metavar="SECONDS",
              help="Wall time between progress lines when stderr is not a terminal (batch "
                   "jobs; a bar is drawn on a terminal); also env SPHCLI_PROGRESS_EVERY.")
@_threading_layer_option
def run(case_file, out, resume, end_time, threads, overrides, overwrite, force, quiet, verbose,
        progress_every, threading_layer):
    """Run CASE_FILE and write its frames, diagnostics and provenance to a run directory
    (messages also go to RUN_DIR/run.log); or, with --resume RUN_DIR, carry a run on from
    its last checkpoint."""
    from sphcli.runlog import level_of

    if quiet and verbose:
        _fail("-q/--quiet and -v/--verbose: give one of them, not both")
    if end_time is not None and not (math.isfinite(end_time) and end_time > 0):
        _fail(f"--end-time: must be > 0, got {end_time:g} (allowed: > 0)")
    if threads is not None and threads > _default_threads():
        _fail(f"--threads: {threads} is more than the {_default_threads()} this machine offers "
              f"(allowed: 1 to {_default_threads()})")
    if resume is not None:
        given = [n for n, v in (("CASE_FILE", case_file), ("-o/--out", out),
                                ("--set", overrides), ("--overwrite", overwrite),
                                ("--force", force)) if v]
        if given:
            _fail(f"--resume: {given[0]} cannot be given with it (the run's own case.toml is "
                  f"used; only --end-time, --threads and the output options apply)")
        _resume(Path(resume), end_time, threads, level_of(quiet, verbose), quiet,
                progress_every, threading_layer)
        return
    if case_file is None:
        _fail("missing CASE_FILE (or --resume RUN_DIR)")
    _run(case_file, out, end_time, threads, overrides, overwrite, force, quiet, verbose,
         progress_every, threading_layer)


def _run(case_file, out, end_time, threads, overrides, overwrite, force, quiet, verbose,
         progress_every, threading_layer):
    from sphcli.io.lock import RunLocked
    from sphcli.runlog import level_of, stderr_logging
    from sphcli.simulation import OutputExists, run_case

    overrides = tuple(overrides) + ((f"time.end={end_time!r}",) if end_time is not None else ())
    case = _load(case_file, overrides)
    threads = threads or _default_threads()
    _start_threads(threading_layer)
    run_dir = Path(out) if out else Path("runs") / Path(case_file).stem
    level = level_of(quiet, verbose)
    try:
        with stderr_logging(level):
            run_case(case, run_dir, threads=threads, overwrite=overwrite,
                     progress=not quiet and sys.stderr.isatty(),
                     progress_every=progress_every, log_level=min(level, logging.INFO),
                     source=str(Path(case_file).resolve()), force=force)
    except (OutputExists, RunLocked) as e:
        _fail(str(e))
    except ValueError as e:
        _fail(f"{case_file}: {e}")
    except BaseException as e:  # noqa: BLE001 - mapped to an exit code, or raised again
        _run_ended(e, run_dir)


def _run_ended(e: BaseException, run_dir: Path):
    """The exit of a run or resume that raised e: 130 for an interrupt, 1 for an I/O error
    (naming the path that failed, a cache say, not only the run's) or a blow-up; anything
    else is raised again."""
    from sphcli.simulation import Interrupted
    from sphcli.solver import BlowUp

    if isinstance(e, (Interrupted, KeyboardInterrupt)):
        click.echo(f"sphcli: interrupted; the frames written so far are in {run_dir} "
                   f"(sphcli run --resume {run_dir} continues it)", err=True)
        sys.exit(EXIT_INTERRUPTED)
    if isinstance(e, OSError):
        _fail(f"{e.filename or run_dir}: {e.strerror or e}", EXIT_FAILED)
    if isinstance(e, BlowUp):
        _fail(f"simulation failed: {e}", EXIT_FAILED)
    raise e


def _resume(run_dir: Path, end_time, threads, level, quiet, progress_every, threading_layer):
    from sphcli.case import CaseError
    from sphcli.checkpoint import CheckpointError
    from sphcli.io.lock import RunLocked
    from sphcli.runlog import stderr_logging
    from sphcli.simulation import ResumeError, resume_run

    _start_threads(threading_layer)
    try:
        with stderr_logging(level):
            resume_run(run_dir, end_time=end_time, threads=threads,
                       progress=not quiet and sys.stderr.isatty(),
                       progress_every=progress_every, log_level=min(level, logging.INFO))
    except (ResumeError, CheckpointError, CaseError, RunLocked) as e:
        _fail(f"--resume: {e}")
    except ValueError as e:
        _fail(f"--resume: {run_dir}: {e}")
    except BaseException as e:  # noqa: BLE001 - mapped to an exit code, or raised again
        _run_ended(e, run_dir)


@cli.command()
@click.argument("case_file", type=click.Path(dir_okay=False))
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one dotted case key (as for run).")
@click.option("--json", "as_json", is_flag=True, help="Print the numbers as one JSON object.")
@click.option("--ranks", type=click.IntRange(min=1), metavar="N",
              help="Also report the decomposition of an MPI run over N ranks (mpiexec -n "
                   "N; docs/mpi.md): slabs, halo particles, memory per rank.")
def check(case_file, overrides, as_json, ranks):
    """Validate CASE_FILE and print the numbers to know before a long run."""
    from sphcli.report import check_report, format_check

    case = _load(case_file, tuple(overrides))
    try:
        rep = check_report(case)
        if ranks is not None:  # sphcli.mpi.report: no MPI is started
            from sphcli.mpi.report import decomposition_report

            rep["mpi"] = decomposition_report(case, ranks)
    except ValueError as e:  # a ModelError, or a ResourceError: too big for this machine
        _fail(f"{case_file}: {e}")
    text = None
    if not as_json:
        text = format_check(rep)
        if ranks is not None:
            from sphcli.mpi.report import format_decomposition

            text += "\n" + format_decomposition(rep["mpi"])
    click.echo(_dumps(rep, indent=2) if as_json else text)
    if as_json:  # the text report ends with them; with --json, stderr says them too
        for w in rep["warnings"]:
            click.echo(f"sphcli: warning: {w}", err=True)


@cli.command()
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the description as JSON.")
def info(run_dir, as_json):
    """Describe a run directory: status (alive, finished, or killed), frames, times, fields,
    particles, provenance. A file that cannot be read is named (exit 2); the rest is still
    described."""
    from sphcli.runinfo import format_info, run_info

    try:
        rep = run_info(Path(run_dir))
    except FileNotFoundError as e:
        _fail(str(e))
    except (OSError, ValueError, KeyError) as e:
        _fail(f"{run_dir}: unreadable run directory: {e}")
    click.echo(_dumps(rep, indent=2) if as_json else format_info(rep))
    for problem in rep["problems"]:
        click.echo(f"sphcli: error: {problem}", err=True)
    if rep["problems"]:
        sys.exit(EXIT_INPUT)


class _FormatList(click.ParamType):
    """Comma-separated export formats, each checked like a click.Choice. The choices come
    from the format registry when first needed (it imports h5py: not for `sphcli --help`)."""

    name = "FORMAT[,FORMAT]"

    def __init__(self, choices):
        self._choices = choices

    @property
    def choices(self) -> tuple[str, ...]:
        return tuple(self._choices())

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        names = tuple(v.strip() for v in str(value).split(",") if v.strip())
        bad = [v for v in names if v not in self.choices]
        if bad or not names:
            self.fail(f"{(bad or [value])[0]!r} is not one of "
                      f"{', '.join(map(repr, self.choices))}", param, ctx)
        return names

    def shell_complete(self, ctx, param, incomplete):
        from click.shell_completion import CompletionItem

        return [CompletionItem(c) for c in self.choices if c.startswith(incomplete)]


def _export_formats():
    from sphcli.io.formats import EXPORT_FORMATS

    return EXPORT_FORMATS


@cli.command("export")
@click.argument("run_dir", type=click.Path())
@click.option("-f", "--format", "formats", default="vtu", show_default=True,
              type=_FormatList(_export_formats),
              help="Formats to write, comma-separated: vtu (VTU frames + particles.pvd) or "
                   "xdmf (particles.xdmf + particles.h5); both open in any ParaView.")
@click.option("-o", "--out", "out", type=click.Path(file_okay=False),
              help="Output folder (default: RUN_DIR/export/).")
@click.option("--frames", metavar="START:STOP:STEP",
              help="Frames to export, as a Python slice of the frame indices (e.g. ::10, "
                   "-1, 5:20), or one index (default: all).")
@click.option("--overwrite", is_flag=True,
              help="Replace an earlier export of these formats in the output folder.")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no summary line.")
def export(run_dir, formats, out, frames, overwrite, quiet):
    """Write a run's frames (from RUN_DIR/particles.vtkhdf) in formats that every ParaView
    opens. Only the files of the chosen formats in the output folder are ever replaced."""
    from sphcli.io.export import ExportError, export_run
    from sphcli.io.formats import FORMATS

    _warn_if_live(run_dir, "exporting")  # safe: only its finished frames are read
    bar = _FrameBar("exporting", quiet)
    try:
        res = export_run(Path(run_dir), formats, out=out, frames=frames, overwrite=overwrite,
                         progress=bar.progress)
    except ExportError as e:
        _fail(str(e))
    except KeyboardInterrupt:
        click.echo("sphcli: export interrupted; nothing was written", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except OSError as e:
        _fail(f"{out or run_dir}: {e.strerror or e}", EXIT_FAILED)
    finally:
        bar.close()
    if not quiet:
        opens = ", ".join(f"{p} ({FORMATS[f].paraview})" for f, p in res.opens.items())
        click.echo(f"exported {len(res.frames)} frames (t = {res.times[0]:g} to "
                   f"{res.times[-1]:g} s): {opens}", err=True)
        if res.bodies:
            click.echo(f"bodies' surfaces (written by the run, any ParaView): "
                       f"{', '.join(map(str, res.bodies))}", err=True)


def _warn_if_live(run_dir, doing: str) -> None:
    """Warn that a run still being written is read (its finished frames only)."""
    from sphcli.io.lock import describe_holder, lock_state

    if Path(run_dir).is_dir():
        live = lock_state(Path(run_dir))
        if live.alive:
            click.echo(f"sphcli: warning: {run_dir} is still being written "
                       f"({describe_holder(live.holder)}); {doing} the frames written "
                       f"so far", err=True)


class _FrameBar:
    """A progress bar over a command's frames, on a terminal only (none with --quiet):
    progress is the callback to hand on (None without a bar), close() ends it."""

    def __init__(self, label: str, quiet: bool):
        self.label = label
        self.bar = None
        self.progress = self._update if not quiet and sys.stderr.isatty() else None

    def _update(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = click.progressbar(length=total, label=self.label, file=sys.stderr)
            self.bar.__enter__()
        self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


@cli.command("surface")
@click.argument("run_dir", type=click.Path())
@click.option("--frames", metavar="START:STOP:STEP",
              help="Frames to reconstruct, as a Python slice of the frame indices (e.g. ::10, "
                   "-1, 5:20), or one index (default: all).")
@click.option("--iso", type=float, metavar="VALUE",
              help="Iso value of the colour field (1 in the bulk of the fluid), 0 < VALUE < 1 "
                   "(default 0.6, splashsurf's).")
@click.option("--smoothing", type=int, metavar="ITERS",
              help="Iterations of splashsurf's weighted Laplacian mesh smoothing, 3D only; 0: "
                   "none (default 10).")
@click.option("--cube-size", "cube", type=float, metavar="FRACTION",
              help="Marching cubes / squares cell, in multiples of the run's dx, 0.05 to 2 "
                   "(default 0.5).")
@click.option("-f", "--format", "formats", default="vtkhdf", show_default=True,
              type=_FormatList(lambda: ("vtkhdf", "vtu")),
              help="What to write, comma-separated: vtkhdf (RUN_DIR/surface.vtkhdf, ParaView "
                   ">= 5.12) or vtu (RUN_DIR/surface/*.vtu + surface.pvd, any ParaView).")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="Threads of the 3D reconstruction (splashsurf's pool).")
@click.option("-q", "--quiet", is_flag=True, help="No progress bar and no summary line.")
def surface(run_dir, frames, iso, smoothing, cube, formats, threads, quiet):
    """Reconstruct the fluid's free surface in each frame of RUN_DIR (read from
    particles.vtkhdf; boundary and body particles left out): a triangle mesh in 3D
    (splashsurf), a closed curve in 2D (marching squares). The particle files are only
    read; the surface files are written atomically. See docs/surfaces.md."""
    from sphcli.surface import SurfaceError, surface_run

    if not quiet:  # its finished frames are read (refused if it writes surfaces itself)
        _warn_if_live(run_dir, "reconstructing")
    bar = _FrameBar("surfaces", quiet)
    try:
        res = surface_run(Path(run_dir), frames=frames, iso=iso, smoothing=smoothing, cube=cube,
                          threads=threads, formats=tuple(formats), progress=bar.progress)
    except SurfaceError as e:
        _fail(str(e))
    except KeyboardInterrupt:
        click.echo("sphcli: surface interrupted; no surface file was replaced", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except OSError as e:
        _fail(f"{e.filename or run_dir}: {e.strerror or e}", EXIT_FAILED)
    finally:
        bar.close()
    if not quiet:
        n = len(res.frames)
        click.echo(f"surfaces of {n} frames (t = {res.times[0]:g} to {res.times[-1]:g} s, "
                   f"{res.seconds / n:.3g} s per frame, up to {max(res.cells)} cells): "
                   f"{', '.join(map(str, res.files))}", err=True)


@cli.command()
@click.argument("case_file", required=False, type=click.Path(dir_okay=False))
@click.option("--threads", default="1,2", show_default=True,
              help="Comma-separated thread counts to measure.")
@click.option("--steps", default=50, show_default=True, type=click.IntRange(min=1),
              help="Timed steps per thread count (after warm-up).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one dotted case key (e.g. particles.dx=0.01).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
@_threading_layer_option
def bench(case_file, threads, steps, overrides, as_json, threading_layer):
    """Time the SPH step per phase.

    CASE_FILE defaults to the packaged dam_break_3d example (see `sphcli cases list`)."""
    from sphcli.bench import format_bench, run_bench
    from sphcli.runlog import stderr_logging

    case_file = case_file or _default_bench_case()
    try:
        counts = [int(t) for t in threads.split(",") if t.strip()]
    except ValueError:
        _fail(f"--threads: {threads!r}: expected comma-separated integers (allowed: e.g. 1,2)")
    if not counts or min(counts) < 1:
        _fail(f"--threads: {threads!r}: thread counts must be >= 1")
    case = _load(case_file, tuple(overrides))
    _start_threads(threading_layer)
    try:
        # Notices (e.g. compiling a model combination) on stderr; the figures on stdout.
        with stderr_logging(logging.INFO):
            res = run_bench(case, counts, steps)
    except ValueError as e:
        _fail(str(e))
    except KeyboardInterrupt:
        sys.exit(EXIT_INTERRUPTED)
    click.echo(_dumps(res) if as_json else format_bench(res))


@cli.command()
@click.argument("study_file", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out", type=click.Path(file_okay=False),
              help="Sweep directory (default: runs/<study name>/).")
@click.option("--executor", type=click.Choice(EXECUTORS),
              help="Where members run: local (default; a process pool here) or dask (Dask "
                   "distributed; the default with --scheduler/--slurm/--slurm-script).")
@click.option("--scheduler", metavar="ADDRESS",
              help="With dask: an existing scheduler, e.g. tcp://host:8786 (default: start a "
                   "LocalCluster).")
@click.option("--workers", type=click.IntRange(min=1),
              help="Members at once here (local pool or LocalCluster; default: cores / threads).")
@click.option("--slurm", is_flag=True,
              help="With dask: start workers as SLURM jobs from the study's [cluster] table.")
@click.option("--slurm-script", is_flag=True,
              help="Print the SLURM job script of the [cluster] table and exit (submits nothing).")
@click.option("--resume", is_flag=True,
              help="Continue a sweep in --out: keep the members that completed, rerun the rest.")
@click.option("--overwrite", is_flag=True, help="Run every member again, replacing results.")
@click.option("--dry-run", is_flag=True,
              help="List the members, parameters, run dirs and estimated cost; run nothing.")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
@_threading_layer_option
def sweep(study_file, out, executor, scheduler, workers, slurm, slurm_script, resume,
          overwrite, dry_run, quiet, threading_layer):
    """Run a parameter study: every member of STUDY_FILE as its own `sphcli run`.

    Exit codes: 0 every member completed, 1 some member failed, 2 bad study or options,
    130 interrupted (--resume continues it)."""
    from sphcli.case import CaseError
    from sphcli.sweep import load_study
    from sphcli.sweep.driver import SweepError, SweepInterrupted, make_plan, run_sweep

    dask_only = [f for f, on in (("--scheduler", scheduler), ("--slurm", slurm),
                                 ("--slurm-script", slurm_script)) if on]
    executor = executor or ("dask" if dask_only else "local")
    if dask_only and executor != "dask":
        _fail(f"{dask_only[0]}: needs --executor dask")
    if scheduler and slurm:
        _fail("--scheduler and --slurm: give one (an existing cluster, or SLURM jobs)")
    if resume and overwrite:
        _fail("--resume and --overwrite: give one")
    try:
        study = load_study(study_file)
        if slurm_script:
            from sphcli.sweep.slurm import job_script

            click.echo(job_script(study))
            return
        plan = make_plan(study, out)
        if dry_run:
            from sphcli.sweep.driver import format_plan

            click.echo(format_plan(plan, resume=resume))
            return
        summary = run_sweep(plan, executor=executor, workers=workers, scheduler=scheduler,
                            slurm=slurm, resume=resume, overwrite=overwrite, quiet=quiet,
                            threading_layer=threading_layer,
                            warn=lambda s: click.echo(f"sphcli: warning: {s}", err=True))
    except (CaseError, SweepError) as e:
        _fail(str(e))
    except SweepInterrupted as e:
        click.echo(f"sphcli: sweep interrupted; sphcli sweep {study_file} --resume "
                   f"{'-o ' + out + ' ' if out else ''}continues it ({e})", err=True)
        sys.exit(EXIT_INTERRUPTED)
    counts = ", ".join(f"{n} {k}" for k, n in summary.counts().items() if n)
    if not quiet:
        click.echo(f"sweep {study.name}: {len(summary.rows)} members: {counts} -> "
                   f"{summary.out / 'sweep.csv'}", err=True)
    if not summary.all_ok():
        sys.exit(EXIT_FAILED)


@cli.group()
def cases():
    """The example cases and studies shipped with sphcli: list them, copy one to edit."""


@cases.command("list")
def cases_list():
    """Name and description of every shipped case and study."""
    from sphcli.case.catalog import examples

    found = examples()
    width = max(len(e.name) for e in found)
    for e in found:
        click.echo(f"{e.name:<{width}}  {e.description}")


@cases.command("copy")
@click.argument("name")
@click.argument("dest", type=click.Path(file_okay=False))
def cases_copy(name, dest):
    """Copy an example case or study into a folder, to run or edit.

    NAME as `sphcli cases list` names it; DEST is created if missing. The files the example
    refers to (a study's case, a motion schedule's CSV) come along, in the same layout.
    Nothing is overwritten: if any file exists already, nothing is copied (exit 2)."""
    from sphcli.case.catalog import CatalogError, copy

    try:
        written = copy(name, Path(dest))
    except CatalogError as e:
        _fail(str(e))
    except OSError as e:
        _fail(f"{dest}: {e.strerror or e}")
    for path in written:
        click.echo(str(path))


@cli.command()
@click.option("--quick", is_flag=True,
              help="Coarse resolutions and short runs (about 1-2 minutes): what the tests run.")
@click.option("-o", "--out", "out", default=str(Path("runs") / "validation"), show_default=True,
              type=click.Path(file_okay=False),
              help="Folder for report.md, metrics.json and the plots (runs go to OUT/_work/).")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True,
              help="Worker threads of each run (the runs go one after another).")
@click.option("--only", multiple=True, metavar="NAME",
              help="Run only this benchmark (repeatable): dam_break_2d, dam_break_3d, "
                   "dam_break_gate, dam_break_pressure (not in --quick unless named), "
                   "hydrostatic, standing_wave, poiseuille, couette, taylor_green.")
@click.option("--overwrite", is_flag=True,
              help="Replace an earlier report in OUT (refused without it; the earlier report "
                   "stays until the new one is complete).")
@click.option("-q", "--quiet", is_flag=True, help="No progress lines.")
def validate(quick, out, threads, only, overwrite, quiet):
    """Run the validation suite against experiments and analytic solutions.

    The cases and the reference data are the ones shipped in the package. Writes
    OUT/report.md (a section per benchmark: set-up, numbers, plot), OUT/metrics.json
    and the PNG plots. Exit codes: 0 every bound held, 1 some bound failed or a benchmark
    could not run (the report says which), 2 bad options or an earlier report in OUT
    without --overwrite."""
    from sphcli.validation.common import ValidationError
    from sphcli.validation.runner import run_suite

    if threads > _default_threads():
        _fail(f"--threads: {threads} is more than the {_default_threads()} this machine offers "
              f"(allowed: 1 to {_default_threads()})")
    log = (lambda s: None) if quiet else (lambda s: click.echo(s, err=True))
    try:
        suite = run_suite(Path(out), quick=quick, threads=threads, only=tuple(only), log=log,
                          overwrite=overwrite)
    except ValidationError as e:
        _fail(str(e))
    except OSError as e:  # the report could not be written (the earlier one is kept)
        click.echo(f"sphcli: {e}", err=True)
        sys.exit(EXIT_FAILED)
    except KeyboardInterrupt:
        click.echo("sphcli: validation interrupted", err=True)
        sys.exit(EXIT_INTERRUPTED)
    held = sum(o.passed for o in suite.outcomes)
    click.echo(f"validation: {held} / {len(suite.outcomes)} benchmarks within their bounds in "
               f"{suite.wall_s:.0f} s -> {Path(out) / 'report.md'}", err=True)
    if not suite.passed:
        sys.exit(EXIT_FAILED)


def main():
    """Entry point. Bare `sphcli` (or a bare group, `sphcli cases`) prints the full help on
    stderr and exits 2, as click does; other usage errors are one line on stderr (exit 2),
    like bad case input; Ctrl-C outside a run exits 130 without a traceback."""
    try:
        rc = cli.main(prog_name="sphcli", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as e:
        e.show()
        sys.exit(EXIT_INPUT)
    except click.UsageError as e:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
        msg = " ".join(e.format_message().split())
        click.echo(f"sphcli: error: {msg}{hint}", err=True)
        sys.exit(EXIT_INPUT)
    except click.ClickException as e:
        click.echo(f"sphcli: error: {' '.join(e.format_message().split())}", err=True)
        sys.exit(e.exit_code)
    except (click.Abort, KeyboardInterrupt):
        click.echo("sphcli: interrupted", err=True)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(rc if isinstance(rc, int) else 0)


if __name__ == "__main__":
    main()
