"""`sphcli surface RUN_DIR`: reconstruct the free surface of a run's frames (read from
RUN_DIR/particles.vtkhdf) into RUN_DIR/surface.vtkhdf and/or RUN_DIR/surface/*.vtu with
RUN_DIR/surface.pvd. Only fluid particles (kind 0) count: boundary and body particles are
left out. The particle files are only read; every surface file is written atomically.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphcli import __version__
from sphcli.io.rundir import Run, RunError

from .reconstruct import (
    DEFAULT_CUBE,
    DEFAULT_ISO,
    DEFAULT_SMOOTHING,
    SurfaceMesh,
    SurfaceParams,
    SurfaceParamsError,
    reconstruct,
)
from .writer import PVD_NAME, VTKHDF_NAME, VTU_DIR, write_pvd, write_vtkhdf_atomic, write_vtu

SURFACE_FORMATS = ("vtkhdf", "vtu")


class SurfaceError(Exception):
    """Bad input: not a run directory, no frames, bad --frames or parameter; one line."""


@dataclass
class SurfaceResult:
    frames: list[int]
    times: list[float]
    files: list[Path]
    cells: list[int]  # per frame: triangles (3D) or segments (2D)
    seconds: float  # wall time of the reconstructions alone


def params_for(run: Run, *, iso: float | None = None, smoothing: int | None = None,
               cube: float | None = None, threads: int = 1) -> SurfaceParams:
    """The run's own dx, H and rho0 with the defaults for what is not given."""
    try:
        return SurfaceParams(dim=run.dim, dx=run.dx, H=run.H, rho0=run.rho0,
                             iso=DEFAULT_ISO if iso is None else float(iso),
                             smoothing=DEFAULT_SMOOTHING if smoothing is None else int(smoothing),
                             cube=DEFAULT_CUBE if cube is None else float(cube),
                             threads=threads)
    except SurfaceParamsError as e:
        raise SurfaceError(str(e)) from None
    except RunError as e:
        raise SurfaceError(str(e)) from None


def _check_not_written_by_a_live_run(run: Run) -> None:
    """A live run with output.surface = true appends to surface.vtkhdf itself: replacing the
    file under it would mix two sets of frames. (A live run without it is fine: its
    finished frames are read.)"""
    from sphcli.io.lock import describe_holder, lock_state

    live = lock_state(run.path)
    if not live.alive:
        return
    try:
        own = run.case is not None and run.case.output.surface
    except Exception:  # noqa: BLE001 - an unreadable case.toml: nothing says it does
        own = False
    if own:
        raise SurfaceError(f"{run.path}: still being written ({describe_holder(live.holder)}) "
                           f"with output.surface = true, which writes {VTKHDF_NAME} itself; "
                           f"run `sphcli surface` after it has ended")


def frame_surface(points: np.ndarray, kind: np.ndarray | None,
                  params: SurfaceParams) -> SurfaceMesh:
    """The surface of one frame's fluid particles (kind 0; all if kind is None)."""
    x = np.asarray(points, dtype=np.float64)
    if kind is not None:
        x = x[np.asarray(kind) == 0]
    return reconstruct(x[:, : params.dim] if x.shape[1] >= params.dim else x, params)


def surface_run(run_dir, *, frames: str | None = None, iso: float | None = None,
                smoothing: int | None = None, cube: float | None = None, threads: int = 1,
                formats: tuple[str, ...] = ("vtkhdf",),
                progress: Callable[[int, int], None] | None = None) -> SurfaceResult:
    """Reconstruct the selected frames (START:STOP:STEP, as `sphcli export --frames`) and
    write them in formats. Raises SurfaceError for bad input before anything is written."""
    import time

    from sphcli.io.export import ExportError, parse_frames

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise SurfaceError(f"{run_dir}: no such run directory")
    bad = [f for f in formats if f not in SURFACE_FORMATS]
    if bad or not formats:
        raise SurfaceError(f"format {', '.join(bad) or '(none)'}: allowed "
                           f"{', '.join(SURFACE_FORMATS)}")
    try:
        run = Run(run_dir)
        n = run.n_frames
    except RunError as e:
        raise SurfaceError(str(e)) from None
    if n == 0:
        raise SurfaceError(f"{run_dir / 'particles.vtkhdf'}: holds no frames yet")
    _check_not_written_by_a_live_run(run)
    try:
        selected = parse_frames(frames, n)
    except ExportError as e:
        raise SurfaceError(str(e)) from None
    params = params_for(run, iso=iso, smoothing=smoothing, cube=cube, threads=threads)
    if params.dim == 2:
        from .colour2d import require_pyvista

        try:
            require_pyvista()
        except ImportError as e:
            raise SurfaceError(str(e)) from None
    attrs = {"case": run.name, "sphcli_version": __version__, "iso": repr(params.iso),
             "smoothing": str(params.smoothing), "cube": repr(params.cube),
             "dx": repr(params.dx), "H": repr(params.H)}
    cells: list[int] = []
    spent = [0.0]

    def meshes():
        for i, k in enumerate(selected):
            fr = run.frame(k)
            t0 = time.perf_counter()
            mesh = frame_surface(fr.points, fr.fields.get("kind"), params)
            spent[0] += time.perf_counter() - t0
            cells.append(len(mesh.cells))
            yield fr.time, int(run.frames.steps[k]), k, mesh
            if progress is not None:
                progress(i + 1, len(selected))

    files: list[Path] = []
    times = [float(run.times[k]) for k in selected]
    entries: list[tuple[float, str]] = []

    def with_vtu(frames):
        """Each frame also as surface/surface_NNNNNN.vtu (NNNNNN: the particle frame)."""
        folder = run_dir / VTU_DIR
        folder.mkdir(exist_ok=True)
        for t, step, k, mesh in frames:
            name = f"surface_{k:06d}.vtu"
            write_vtu(folder / name, mesh)
            entries.append((t, f"{VTU_DIR}/{name}"))
            yield t, step, k, mesh

    frames_out = with_vtu(meshes()) if "vtu" in formats else meshes()
    if "vtkhdf" in formats:
        write_vtkhdf_atomic(run_dir / VTKHDF_NAME, params.dim, attrs,
                            ((t, step, mesh) for t, step, _, mesh in frames_out))
        files.append(run_dir / VTKHDF_NAME)
    else:
        for _ in frames_out:
            pass
    if "vtu" in formats:
        write_pvd(run_dir / PVD_NAME, entries, attrs)
        files.append(run_dir / PVD_NAME)
    return SurfaceResult(selected, times, files, cells, spent[0])
