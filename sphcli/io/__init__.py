"""Particle and diagnostics output of sphcli runs, and readers for it."""

from .diagnostics import DiagnosticsCSV, read_diagnostics
from .read import VTKHDFRun, read_csv, read_pvd, read_vtkhdf
from .vtkhdf import VTKHDFWriter
from .vtu import VTUWriter

# Output format name (as in the case file / CLI) -> writer class. All writers take
# (run_dir, dimension, attrs, compression=...) and offer write(time, step, points, fields), close().
WRITERS = {"vtkhdf": VTKHDFWriter, "vtu": VTUWriter}

__all__ = [
    "WRITERS",
    "VTKHDFWriter",
    "VTUWriter",
    "VTKHDFRun",
    "read_vtkhdf",
    "read_pvd",
    "read_csv",
    "DiagnosticsCSV",
    "read_diagnostics",
]
