"""`sphcli export`: make other formats from a run's particles.vtkhdf (the source of truth).

The frames are read one at a time and handed to the same writers the run loop uses
(sphcli.io.formats.FORMATS), so an exported VTU or XDMF frame holds exactly what the run
would have written in that format. Everything is written into a staging folder inside the
output folder and moved into place only once every frame is written: a failed or interrupted
export leaves no partial files and leaves an earlier export as it was.
"""

from __future__ import annotations

import pathlib
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass

from .bodies import BODY_DIR
from .formats import EXPORT_FORMATS, FORMATS
from .read import VTKHDFRun
from .vtkhdf import FILENAME as VTKHDF_NAME
from .vtu import PVD_NAME

EXPORT_DIR = "export"  # default output folder, inside the run directory
STAGING_PREFIX = ".sphcli-export-"


class ExportError(ValueError):
    """Bad input (not a run directory, unreadable file, bad --frames, existing export)."""


@dataclass
class ExportResult:
    out: pathlib.Path
    formats: tuple[str, ...]
    frames: list[int]  # indices into the run's frames
    times: list[float]
    opens: dict[str, pathlib.Path]  # format -> the file to open in ParaView
    # The bodies' surfaces: the run writes them as VTU + .pvd already (any ParaView), so
    # they are not exported again; listed so the user knows where they are.
    bodies: list[pathlib.Path]


def parse_frames(text: str | None, n_frames: int) -> list[int]:
    """Frame indices selected by START:STOP:STEP (Python slice rules, each part optional,
    negative counts from the end, STEP >= 1) or by a single index K."""
    if text is None:
        return list(range(n_frames))
    allowed = (f"allowed: START:STOP:STEP, each an optional integer, STEP >= 1, or one frame "
               f"index; the run has {n_frames} frames, 0 to {n_frames - 1}")
    parts = text.split(":")
    try:
        nums = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise ExportError(f"--frames {text!r}: not integers ({allowed})") from None
    if len(parts) == 1:
        k = nums[0]
        if k is None or not -n_frames <= k < n_frames:
            raise ExportError(f"--frames {text!r}: no such frame ({allowed})")
        return [k % n_frames]
    if len(parts) > 3:
        raise ExportError(f"--frames {text!r}: too many ':' ({allowed})")
    start, stop, step = (nums + [None])[:3]
    if step is not None and step < 1:
        raise ExportError(f"--frames {text!r}: STEP must be >= 1 ({allowed})")
    selected = list(range(n_frames))[slice(start, stop, step)]
    if not selected:
        raise ExportError(f"--frames {text!r}: selects no frames ({allowed})")
    return selected


def open_source(run_dir: pathlib.Path) -> VTKHDFRun:
    """The run's particles.vtkhdf, or an ExportError that says what is wrong."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: not a directory (expected an sphcli run directory)")
    src = run_dir / VTKHDF_NAME
    if not src.is_file():
        if (run_dir / PVD_NAME).is_file():
            raise ExportError(f"{run_dir}: no {VTKHDF_NAME} to export from; this run wrote "
                              f"vtu only: {run_dir / PVD_NAME} opens in any ParaView as it is")
        if not (run_dir / "run.json").is_file():
            raise ExportError(f"{run_dir}: not an sphcli run directory (no run.json, no "
                              f"{VTKHDF_NAME})")
        raise ExportError(f"{run_dir}: no {VTKHDF_NAME} (the run wrote no vtkhdf frames; "
                          f"output.formats must include \"vtkhdf\" to export)")
    try:
        run = VTKHDFRun(src)
    except (OSError, KeyError, ValueError) as e:
        raise ExportError(f"{src}: unreadable VTKHDF file ({e})") from None
    if run.n_frames == 0:
        raise ExportError(f"{src}: holds no frames yet")
    return run


def planned_files(out: pathlib.Path, formats) -> list[pathlib.Path]:
    """Files of these formats already in out: what --overwrite replaces (and nothing else)."""
    found = []
    for name in formats:
        for pattern in FORMATS[name].files:
            found += sorted(p for p in out.glob(pattern) if p.is_file())
    return found


def export_run(run_dir, formats, out=None, frames: str | None = None, overwrite: bool = False,
               progress: Callable[[int, int], None] | None = None) -> ExportResult:
    """Write the selected frames of run_dir/particles.vtkhdf in each of formats into out
    (default run_dir/export/). Raises ExportError for bad input, before writing anything."""
    run_dir = pathlib.Path(run_dir)
    if isinstance(formats, str):
        formats = formats.split(",")
    formats = tuple(dict.fromkeys(formats))  # in the order given, once each
    unknown = [f for f in formats if f not in EXPORT_FORMATS]
    if unknown or not formats:
        raise ExportError(f"--format {','.join(unknown) or '(none)'}: allowed: "
                          f"{', '.join(EXPORT_FORMATS)}")
    run = open_source(run_dir)
    selected = parse_frames(frames, run.n_frames)
    out = pathlib.Path(out) if out is not None else run_dir / EXPORT_DIR
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: exists and is not a directory")
    existing = planned_files(out, formats) if out.is_dir() else []
    if existing and not overwrite:
        shown = ", ".join(str(p.relative_to(out)) for p in existing[:3])
        more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
        raise ExportError(f"{out}: holds an earlier export ({shown}{more}); use --overwrite "
                          f"to replace it, or -o to choose another folder")

    out.mkdir(parents=True, exist_ok=True)
    staging = pathlib.Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
    try:
        attrs = {**run.attrs, "exported_from": str(run.path.resolve())}
        writers = [FORMATS[f].writer(staging, run.dimension, attrs) for f in formats]
        dim = run.dimension
        for i, k in enumerate(selected):
            try:
                points, fields = run.frame(k)
            except (OSError, KeyError, ValueError) as e:
                raise ExportError(f"{run.path}: frame {k} unreadable ({e})") from None
            for w in writers:
                w.write(float(run.times[k]), int(run.steps[k]), points[:, :dim], fields)
            if progress is not None:
                progress(i + 1, len(selected))
        for w in writers:
            w.close()
        # Every frame is written: only now replace the earlier export's files.
        for p in existing:
            p.unlink()
        for p in sorted(staging.rglob("*")):
            if p.is_file():
                target = out / p.relative_to(staging)
                target.parent.mkdir(parents=True, exist_ok=True)
                p.replace(target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return ExportResult(out, formats, selected, [float(run.times[k]) for k in selected],
                        {f: out / FORMATS[f].opens for f in formats},
                        sorted((run_dir / BODY_DIR).glob("*.pvd")))
