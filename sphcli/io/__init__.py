"""Particle and diagnostics output of sphcli runs, and readers for it."""

from .diagnostics import DiagnosticsCSV, read_diagnostics
from .formats import EXPORT_FORMATS, FORMATS, WRITERS, Format, FrameWriter, output_note
from .read import VTKHDFRun, read_csv, read_pvd, read_vtkhdf
from .vtkhdf import VTKHDFWriter
from .vtu import VTUWriter
from .xdmf import XDMFWriter

__all__ = [
    "FORMATS",
    "EXPORT_FORMATS",
    "WRITERS",
    "Format",
    "FrameWriter",
    "output_note",
    "VTKHDFWriter",
    "VTUWriter",
    "XDMFWriter",
    "VTKHDFRun",
    "read_vtkhdf",
    "read_pvd",
    "read_csv",
    "DiagnosticsCSV",
    "read_diagnostics",
]
