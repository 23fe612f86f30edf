"""The particle-frame writers' one interface, and the registry of output formats.

Every frame writer is opened by its constructor, takes frames with write() and is finished by
close(); the run loop (sphcli.simulation) and `sphcli export` (sphcli.io.export) drive them the
same way. Each format also says which files it writes (so that export can refuse to replace, or
replace only, its own files) and which ParaView opens it (for the run's log line and the docs).
"""

from __future__ import annotations

import pathlib
import shlex
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .vtkhdf import FILENAME as VTKHDF_NAME
from .vtkhdf import VTKHDFWriter
from .vtu import PVD_NAME, VTU_DIR, VTUWriter
from .xdmf import H5_NAME, XDMF_NAME, XDMFWriter


@runtime_checkable
class FrameWriter(Protocol):
    """open: cls(out_dir, dimension, attrs, compression=...); then write() per frame; close().

    points are (N, dimension); fields map a name to an (N,) or (N, k) array (see
    sphcli.io.vtkhdf.prepare_frame). Every frame is complete on disk when write() returns."""

    n_frames: int

    def write(self, time: float, step: int, points: np.ndarray,
              fields: dict[str, np.ndarray]) -> None: ...

    def close(self) -> None: ...


# ParaView's reader for VTKHDF PolyData (temporal) needs VTK >= 9.3, i.e. ParaView >= 5.12:
# ParaView 5.11 (Debian 12) and 5.10 (Ubuntu 22.04) say "No reader found". VTU + .pvd and
# XDMF (the "XDMF Reader", Xdmf2) are read by every ParaView 5.
ANY_PARAVIEW = "any ParaView"


@dataclass(frozen=True)
class Format:
    name: str
    writer: type
    opens: str  # the file to open in ParaView, relative to the output folder
    files: tuple[str, ...]  # glob patterns of every file the writer makes, relative
    paraview: str  # which ParaView opens it, as the log line and docs say it
    paraview_min: tuple[int, int] | None  # oldest ParaView that opens it; None: every one
    in_case: bool  # allowed in a case's output.formats (else only `sphcli export`)
    derived: bool  # `sphcli export` can make it from particles.vtkhdf


FORMATS: dict[str, Format] = {
    f.name: f for f in (
        Format("vtkhdf", VTKHDFWriter, VTKHDF_NAME, (VTKHDF_NAME,),
               "ParaView >= 5.12", (5, 12), in_case=True, derived=False),
        Format("vtu", VTUWriter, PVD_NAME, (PVD_NAME, f"{VTU_DIR}/particles_*.vtu"),
               ANY_PARAVIEW, None, in_case=True, derived=True),
        # Export-only for now: allowing it in output.formats is this flag (its writer appends
        # per frame like the others), left off to keep the case schema unchanged.
        Format("xdmf", XDMFWriter, XDMF_NAME, (XDMF_NAME, H5_NAME),
               ANY_PARAVIEW, None, in_case=False, derived=True),
    )
}

# Output format name (as in the case file) -> writer class; simulation.py, bench.py and the
# case schema use this. All take (run_dir, dimension, attrs, compression=...).
WRITERS = {name: f.writer for name, f in FORMATS.items() if f.in_case}
EXPORT_FORMATS = tuple(name for name, f in FORMATS.items() if f.derived)


def output_note(formats, run_dir: str | pathlib.Path = "RUN_DIR") -> str:
    """The run's start-up log line about what opens its frames, e.g.
    "output: particles.vtkhdf (ParaView >= 5.12); older ParaView: sphcli export RUN --format vtu".
    """
    fs = [FORMATS[name] for name in formats]
    note = "output: " + ", ".join(f"{f.opens} ({f.paraview})" for f in fs)
    if not any(f.paraview_min is None for f in fs):
        oldest = min(f.paraview_min for f in fs)
        note += (f"; ParaView < {oldest[0]}.{oldest[1]}: sphcli export "
                 f"{shlex.quote(str(run_dir))} --format vtu")
    return note
